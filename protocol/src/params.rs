//! The parameters a batch carries to every rollout: theta_d of each physics domain
//! ([`DomainParams`]) and the cost weights with their workspace ([`CostParams`],
//! [`Workspace`]). All are `#[repr(C)]` plain data and travel bit-exact in
//! [`crate::wire::PlanHeader`].

use iceoryx2::prelude::ZeroCopySend;

/// Physical parameters of one randomized physics domain, theta_d (Section III-D).
///
/// Scales are relative to the nominal object of the loaded scene.
#[repr(C)]
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
)]
pub struct DomainParams {
    /// Object mass multiplier; the inertia is scaled by the same factor.
    pub mass_scale: f64,
    /// Multiplier on the object's sliding friction coefficient.
    pub friction_scale: f64,
}

impl DomainParams {
    /// The nominal model: every scale at 1.
    pub const NOMINAL: DomainParams = DomainParams { mass_scale: 1.0, friction_scale: 1.0 };
}

impl Default for DomainParams {
    fn default() -> Self {
        Self::NOMINAL
    }
}

/// Axis-aligned workspace box for the object centre, used by Eq. (20).
#[repr(C)]
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
)]
pub struct Workspace {
    pub x_min: f64,
    pub x_max: f64,
    pub y_min: f64,
    pub y_max: f64,
}

/// Everything a rollout needs to score a trajectory: the weights of Eq. (19),
/// the KL weight of Eq. (12), the terminal-cost weight and the workspace of Eq. (20).
/// The planner's config is the single source; it travels with every batch.
#[repr(C)]
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
)]
pub struct CostParams {
    /// w_p: weight on the squared planar object-to-target distance.
    pub w_pos: f64,
    /// w_g: weight on the squared gripper-to-approach-point distance.
    pub w_grip: f64,
    /// w_theta: weight on the squared orientation error.
    pub w_ori: f64,
    /// eta: weight of the KL penalty of Eq. (12); 0 disables it.
    pub eta: f64,
    /// Weight of the terminal cost phi(x_T) (the state part of Eq. (19) at x_T).
    pub terminal_weight: f64,
    /// Distance (m) of the approach point behind the object, p_app.
    pub approach_offset: f64,
    /// Workspace bounds for the constraint c(x) of Eq. (20).
    pub workspace: Workspace,
}

impl CostParams {
    /// Every weight, the offset and the workspace bounds at 0 (a placeholder).
    pub const ZERO: CostParams = CostParams {
        w_pos: 0.0,
        w_grip: 0.0,
        w_ori: 0.0,
        eta: 0.0,
        terminal_weight: 0.0,
        approach_offset: 0.0,
        workspace: Workspace { x_min: 0.0, x_max: 0.0, y_min: 0.0, y_max: 0.0 },
    };
}
