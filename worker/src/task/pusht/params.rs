//! Push-T's parameters and how they travel: the `[cost]` weights and the table's
//! edges ([`PushTParams`], in a [`TaskParams`] block of layout [`PARAMS_VERSION`]),
//! and the two domain parameters online randomization varies ([`DOMAIN_PARAMS`]).

use pgcem_protocol::TaskParams;

use crate::task::plant::Workspace;
pub use crate::task::scales::DomainScales;
use crate::task::DomainParamSpec;

/// Version of the layout of [`PushTParams::encode`].
pub const PARAMS_VERSION: u32 = 1;

/// The `[cost]` weights and their defaults, in block order.
pub const COST_WEIGHTS: [(&str, f64); 6] = [
    ("w_pos", 10.0),
    ("w_ori", 0.5),
    ("w_prox", 2.0),
    ("w_ctrl", 0.01),
    ("prox_radius", 0.08),
    ("terminal_weight", 1.0),
];

/// Names of the values of [`PushTParams::encode`], in order.
pub const PARAM_NAMES: [&str; 10] =
    ["w_pos", "w_ori", "w_prox", "w_ctrl", "prox_radius", "terminal_weight", "x_min", "x_max", "y_min", "y_max"];

/// The table's edges: the block's centre must stay on the 0.5 m square around the
/// origin (the constraint c(x)).
pub const TABLE: Workspace = Workspace { x_min: -0.25, x_max: 0.25, y_min: -0.25, y_max: 0.25 };

/// theta_d of Push-T, relative to the scene file.
pub const DOMAIN_PARAMS: [DomainParamSpec; 2] = [
    DomainParamSpec {
        name: "mass_scale",
        doc: "block mass multiplier; the inertia is scaled by the same factor",
        nominal: 1.0,
        range: [0.5, 2.0],
    },
    DomainParamSpec {
        name: "friction_scale",
        doc: "multiplier on the table's friction on the block and on the block's sliding friction",
        nominal: 1.0,
        range: [0.5, 1.5],
    },
];

/// What a Push-T rollout needs to score a trajectory (besides the KL weight).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PushTParams {
    /// Weight on the squared planar block-to-target distance.
    pub w_pos: f64,
    /// Weight on the squared orientation error (rad).
    pub w_ori: f64,
    /// Weight on the squared distance of the pusher beyond `prox_radius` from the block.
    pub w_prox: f64,
    /// Weight on the squared normalised action (control effort).
    pub w_ctrl: f64,
    /// Pusher-to-block distance (m) within which the proximity term is 0.
    pub prox_radius: f64,
    /// Weight of the terminal cost: the stage cost at x_T.
    pub terminal_weight: f64,
    /// The table's edges for c(x).
    pub table: Workspace,
}

impl PushTParams {
    /// The parameters of `[cost]` weights in [`COST_WEIGHTS`] order and the table.
    pub fn from_weights(w: &[f64], table: &Workspace) -> PushTParams {
        let [w_pos, w_ori, w_prox, w_ctrl, prox_radius, terminal_weight] =
            w.try_into().expect("the six Push-T [cost] weights");
        PushTParams { w_pos, w_ori, w_prox, w_ctrl, prox_radius, terminal_weight, table: *table }
    }

    /// The block that carries these parameters to every rollout.
    pub fn encode(&self) -> TaskParams {
        let t = &self.table;
        let values = [
            self.w_pos,
            self.w_ori,
            self.w_prox,
            self.w_ctrl,
            self.prox_radius,
            self.terminal_weight,
            t.x_min,
            t.x_max,
            t.y_min,
            t.y_max,
        ];
        TaskParams::new(PARAMS_VERSION, &values).expect("the Push-T layout fits the protocol's block")
    }

    /// The parameters a block of [`PushTParams::encode`] carries.
    pub fn decode(block: &TaskParams) -> Result<PushTParams, String> {
        if block.version != PARAMS_VERSION {
            return Err(format!("pusht task parameters of layout v{}, this build reads v{PARAMS_VERSION}", block.version));
        }
        match *block.values() {
            [w_pos, w_ori, w_prox, w_ctrl, prox_radius, terminal_weight, x_min, x_max, y_min, y_max] => {
                Ok(PushTParams {
                    w_pos,
                    w_ori,
                    w_prox,
                    w_ctrl,
                    prox_radius,
                    terminal_weight,
                    table: Workspace { x_min, x_max, y_min, y_max },
                })
            }
            ref other => Err(format!("pusht task parameters: {} values, the layout has {}", other.len(), PARAM_NAMES.len())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_round_trip_in_the_named_order_and_other_layouts_are_refused() {
        let weights: Vec<f64> = COST_WEIGHTS.iter().map(|w| w.1).collect();
        let p = PushTParams::from_weights(&weights, &TABLE);
        let block = p.encode();
        assert_eq!(block.values(), &[10.0, 0.5, 2.0, 0.01, 0.08, 1.0, -0.25, 0.25, -0.25, 0.25]);
        assert_eq!(PushTParams::decode(&block), Ok(p));
        assert_eq!(PARAM_NAMES.len(), block.values().len());
        assert!(PushTParams::decode(&TaskParams { version: 2, ..block }).unwrap_err().contains("v2"));
        assert!(PushTParams::decode(&TaskParams::new(1, &[1.0; 9]).unwrap()).is_err());
        let d = DomainScales { mass_scale: 1.5, friction_scale: 0.7 };
        assert_eq!(DomainScales::decode(&d.encode()), Ok(d));
        assert!(DomainScales { mass_scale: 0.0, friction_scale: 1.0 }.check().is_err());
    }
}
