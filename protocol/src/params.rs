//! The parameters a batch carries to every rollout, as plain numbers whose meaning
//! the task declares: theta_d of each physics domain ([`DomainParams`]) and the
//! task's own parameters ([`TaskParams`]: its cost weights, its workspace, ...).
//! Both are `#[repr(C)]` plain data and travel bit-exact in
//! [`crate::wire::PlanHeader`]; the protocol knows no task, only how many values
//! there are and which layout version the task gave them.

use iceoryx2::prelude::ZeroCopySend;

use crate::dims::{MAX_DOMAIN_PARAMS, MAX_TASK_PARAMS};

/// Physical parameters of one randomized physics domain, theta_d (Section III-D):
/// the values of the task's declared domain parameters, in the order it declares them.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
pub struct DomainParams {
    /// Number of valid entries of `values`.
    pub len: u32,
    /// Keeps the layout free of implicit padding.
    pub reserved: u32,
    /// The values; entries from `len` on are 0.
    pub values: [f64; MAX_DOMAIN_PARAMS],
}

/// Why a list of values does not fit a fixed-size parameter block.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what}: {len} values given; the protocol carries at most {max}")]
pub struct TooManyValues {
    pub what: &'static str,
    pub len: usize,
    pub max: usize,
}

/// Copies `values` into a zero-filled block of `N`.
fn block<const N: usize>(what: &'static str, values: &[f64]) -> Result<[f64; N], TooManyValues> {
    if values.len() > N {
        return Err(TooManyValues { what, len: values.len(), max: N });
    }
    let mut out = [0.0; N];
    out[..values.len()].copy_from_slice(values);
    Ok(out)
}

impl DomainParams {
    /// The domain with these values (in the task's declared order).
    pub fn new(values: &[f64]) -> Result<DomainParams, TooManyValues> {
        Ok(DomainParams {
            len: values.len() as u32,
            reserved: 0,
            values: block("domain parameters", values)?,
        })
    }

    /// The valid values.
    pub fn values(&self) -> &[f64] {
        &self.values[..(self.len as usize).min(MAX_DOMAIN_PARAMS)]
    }
}

/// A task's own parameters, laid out by the task (the version of its layout and
/// the values): its cost weights, its workspace, its terminal-cost weight.
/// The planner's config is the single source; they travel with every batch.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
pub struct TaskParams {
    /// The task's version of this layout (a task bumps it when the meaning of a value changes).
    pub version: u32,
    /// Number of valid entries of `values`.
    pub len: u32,
    /// The values; entries from `len` on are 0.
    pub values: [f64; MAX_TASK_PARAMS],
}

impl TaskParams {
    /// No values (a placeholder, or a task without parameters).
    pub const EMPTY: TaskParams = TaskParams { version: 0, len: 0, values: [0.0; MAX_TASK_PARAMS] };

    /// The block of layout `version` holding `values`.
    pub fn new(version: u32, values: &[f64]) -> Result<TaskParams, TooManyValues> {
        Ok(TaskParams { version, len: values.len() as u32, values: block("task parameters", values)? })
    }

    /// The valid values.
    pub fn values(&self) -> &[f64] {
        &self.values[..(self.len as usize).min(MAX_TASK_PARAMS)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_hold_their_values_and_refuse_too_many() {
        let d = DomainParams::new(&[1.5, 0.7]).unwrap();
        assert_eq!(d.values(), &[1.5, 0.7]);
        assert!(d.values[2..].iter().all(|&v| v == 0.0));
        let p = TaskParams::new(3, &[10.0, 5.0, 1.0]).unwrap();
        assert_eq!((p.version, p.values()), (3, &[10.0, 5.0, 1.0][..]));
        let e = DomainParams::new(&[1.0; MAX_DOMAIN_PARAMS + 1]).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "domain parameters: {} values given; the protocol carries at most {MAX_DOMAIN_PARAMS}",
                MAX_DOMAIN_PARAMS + 1
            )
        );
        assert!(TaskParams::new(1, &[0.0; MAX_TASK_PARAMS + 1]).is_err());
        assert_eq!(TaskParams::EMPTY.values(), &[] as &[f64]);
    }
}
