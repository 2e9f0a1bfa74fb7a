//! Per-domain physics parameters theta_d (Section III-D, Table V): applied to a
//! private copy of the nominal model (`mj_copyModel`), then `mj_setConst`.

use super::params::DomainScales;
use crate::mujoco::{MjError, Model};

/// Returns a copy of `nominal` with the object's mass and inertia scaled by
/// `mass_scale` and the sliding friction of its geoms by `friction_scale`,
/// with the model's derived constants recomputed by `mj_setConst`.
pub fn apply(
    nominal: &Model,
    object_body: usize,
    object_geoms: &[usize],
    params: &DomainScales,
) -> Result<Model, MjError> {
    params.check()?;
    let mut m = nominal.try_clone()?;
    m.body_mass_mut()[object_body] *= params.mass_scale;
    for k in 0..3 {
        m.body_inertia_mut()[3 * object_body + k] *= params.mass_scale;
    }
    for &g in object_geoms {
        m.geom_friction_mut()[3 * g] *= params.friction_scale;
    }
    m.set_const();
    Ok(m)
}
