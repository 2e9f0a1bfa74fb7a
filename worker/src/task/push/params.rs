//! The push task's parameters and how they travel: the cost weights of Eq. (19) with
//! the terminal weight and the approach offset, the workspace of Eq. (20)
//! ([`CostParams`], in a [`TaskParams`] block of layout [`PARAMS_VERSION`]), and the
//! two domain parameters online randomization varies ([`DOMAIN_PARAMS`]: object mass
//! and sliding friction scales, in a [`DomainParams`]).

use pgcem_protocol::TaskParams;

pub use crate::task::plant::Workspace;
pub use crate::task::scales::DomainScales;
use crate::task::DomainParamSpec;

/// Version of the layout of [`CostParams::encode`]; bump it when a value changes meaning.
pub const PARAMS_VERSION: u32 = 1;

/// Names of the values of [`CostParams::encode`], in order.
pub const PARAM_NAMES: [&str; 9] =
    ["w_pos", "w_grip", "w_ori", "terminal_weight", "approach_offset", "x_min", "x_max", "y_min", "y_max"];

/// theta_d of the push task: scales relative to the nominal object of the scene
/// (Section III-D, Table V), with their default randomization ranges.
pub const DOMAIN_PARAMS: [DomainParamSpec; 2] = [
    DomainParamSpec {
        name: "mass_scale",
        doc: "object mass multiplier; the inertia is scaled by the same factor",
        nominal: 1.0,
        range: [0.5, 2.0],
    },
    DomainParamSpec {
        name: "friction_scale",
        doc: "multiplier on the object's sliding friction coefficient",
        nominal: 1.0,
        range: [0.3, 2.0],
    },
];

/// Everything a push rollout needs to score a trajectory besides the KL weight
/// (the algorithm's): the weights of Eq. (19), the terminal-cost weight, the approach
/// offset and the workspace of Eq. (20). The planner's config is the single source.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CostParams {
    /// w_p: weight on the squared planar object-to-target distance.
    pub w_pos: f64,
    /// w_g: weight on the squared gripper-to-approach-point distance.
    pub w_grip: f64,
    /// w_theta: weight on the squared orientation error.
    pub w_ori: f64,
    /// Weight of the terminal cost phi(x_T) (the state part of Eq. (19) at x_T).
    pub terminal_weight: f64,
    /// Distance (m) of the approach point behind the object, p_app.
    pub approach_offset: f64,
    /// Workspace bounds for the constraint c(x) of Eq. (20).
    pub workspace: Workspace,
}

/// A task-parameter block that is not the push task's.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamsError {
    #[error("push task parameters of layout v{found}, this build reads v{PARAMS_VERSION}")]
    Version { found: u32 },
    #[error("push task parameters: {found} values, the layout has {}", PARAM_NAMES.len())]
    Length { found: usize },
}

impl CostParams {
    /// The block that carries these parameters to every rollout.
    pub fn encode(&self) -> TaskParams {
        let w = &self.workspace;
        let values = [
            self.w_pos,
            self.w_grip,
            self.w_ori,
            self.terminal_weight,
            self.approach_offset,
            w.x_min,
            w.x_max,
            w.y_min,
            w.y_max,
        ];
        TaskParams::new(PARAMS_VERSION, &values).expect("the push layout fits the protocol's block")
    }

    /// The parameters a block of [`CostParams::encode`] carries.
    pub fn decode(block: &TaskParams) -> Result<CostParams, ParamsError> {
        if block.version != PARAMS_VERSION {
            return Err(ParamsError::Version { found: block.version });
        }
        let v = block.values();
        if v.len() != PARAM_NAMES.len() {
            return Err(ParamsError::Length { found: v.len() });
        }
        Ok(CostParams {
            w_pos: v[0],
            w_grip: v[1],
            w_ori: v[2],
            terminal_weight: v[3],
            approach_offset: v[4],
            workspace: Workspace { x_min: v[5], x_max: v[6], y_min: v[7], y_max: v[8] },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pgcem_protocol::DomainParams;

    #[test]
    fn cost_params_round_trip_in_the_named_order() {
        let c = CostParams {
            w_pos: 10.0,
            w_grip: 5.0,
            w_ori: 1.0,
            terminal_weight: 2.0,
            approach_offset: 0.1,
            workspace: Workspace { x_min: 0.3, x_max: 0.75, y_min: -0.5, y_max: 0.7 },
        };
        let block = c.encode();
        assert_eq!(block.values(), &[10.0, 5.0, 1.0, 2.0, 0.1, 0.3, 0.75, -0.5, 0.7]);
        assert_eq!(CostParams::decode(&block), Ok(c));
        let old = TaskParams { version: PARAMS_VERSION + 1, ..block };
        assert_eq!(CostParams::decode(&old), Err(ParamsError::Version { found: PARAMS_VERSION + 1 }));
        let short = TaskParams::new(PARAMS_VERSION, &[1.0; 8]).unwrap();
        assert_eq!(CostParams::decode(&short), Err(ParamsError::Length { found: 8 }));
    }

    #[test]
    fn domain_scales_round_trip_and_name_the_declared_parameters() {
        let d = DomainScales { mass_scale: 1.5, friction_scale: 0.7 };
        assert_eq!(d.encode().values(), &[1.5, 0.7]);
        assert_eq!(DomainScales::decode(&d.encode()), Ok(d));
        let e = DomainScales::decode(&DomainParams::new(&[1.0]).unwrap()).unwrap_err();
        assert_eq!(e.to_string(), "domain parameters: 1 values, the task declares 2 (mass_scale, friction_scale)");
    }
}
