//! The plant conditions of Table V: how the simulated "real" object differs from
//! the planner's nominal model in an episode.

use pgcem_protocol::DomainParams;
use pgcem_worker::task::Task;

use crate::names::named_enum;

named_enum! {
    /// Plant perturbations of Table V (the planner keeps its own model).
    Condition, "condition" {
        Nominal => "nominal",
        Light => "light",
        Heavy => "heavy",
        Slippery => "slippery",
        Sticky => "sticky",
        LightSlippery => "light-slippery",
    }
}

impl Condition {
    /// Table V: the plant's mass and friction scales.
    pub fn scales(self) -> (f64, f64) {
        match self {
            Condition::Nominal => (1.0, 1.0),
            Condition::Light => (0.5, 1.0),
            Condition::Heavy => (2.0, 1.0),
            Condition::Slippery => (1.0, 0.3),
            Condition::Sticky => (1.0, 2.0),
            Condition::LightSlippery => (0.5, 0.5),
        }
    }

    /// theta_d of the plant of task `T`: its domain parameters `mass_scale` and
    /// `friction_scale` at the condition's scales, every other one at its nominal value.
    pub fn params<T: Task>(self) -> DomainParams {
        let (m, f) = self.scales();
        let values: Vec<f64> = T::DOMAIN_PARAMS
            .iter()
            .map(|p| match p.name {
                "mass_scale" => m,
                "friction_scale" => f,
                _ => p.nominal,
            })
            .collect();
        DomainParams::new(&values).expect("a task declares at most MAX_DOMAIN_PARAMS domain parameters")
    }
}
