//! Mass and friction scales relative to a scene's nominal object: the domain
//! parameters theta_d of both shipped tasks (Section III-D, Table V), in the order
//! `mass_scale`, `friction_scale` on the wire.

use pgcem_protocol::DomainParams;

use crate::mujoco::MjError;

/// theta_d as two multipliers of the nominal object's mass and friction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DomainScales {
    pub mass_scale: f64,
    pub friction_scale: f64,
}

/// A domain-parameter block that is not two scales.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("domain parameters: {found} values, the task declares 2 (mass_scale, friction_scale)")]
pub struct NotTwoScales {
    pub found: usize,
}

impl DomainScales {
    /// The nominal model: every scale at 1.
    pub const NOMINAL: DomainScales = DomainScales { mass_scale: 1.0, friction_scale: 1.0 };

    /// The wire form: `[mass_scale, friction_scale]`.
    pub fn encode(&self) -> DomainParams {
        DomainParams::new(&[self.mass_scale, self.friction_scale]).expect("two values fit")
    }

    /// The scales a [`DomainScales::encode`] block carries.
    pub fn decode(params: &DomainParams) -> Result<DomainScales, NotTwoScales> {
        match *params.values() {
            [mass_scale, friction_scale] => Ok(DomainScales { mass_scale, friction_scale }),
            ref other => Err(NotTwoScales { found: other.len() }),
        }
    }

    /// Both scales must be positive finite numbers.
    pub fn check(&self) -> Result<(), MjError> {
        for (name, v) in [("mass_scale", self.mass_scale), ("friction_scale", self.friction_scale)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(MjError::Model(format!(
                    "domain parameter {name} must be a positive finite number, got {v}"
                )));
            }
        }
        Ok(())
    }
}
