//! The plant conditions of Table V: how the simulated "real" object differs from
//! the planner's nominal model in an episode.

use pgcem_worker::task::push::params::DomainScales;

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
    /// Table V: mass and friction scales of the plant.
    pub fn params(self) -> DomainScales {
        let (m, f) = match self {
            Condition::Nominal => (1.0, 1.0),
            Condition::Light => (0.5, 1.0),
            Condition::Heavy => (2.0, 1.0),
            Condition::Slippery => (1.0, 0.3),
            Condition::Sticky => (1.0, 2.0),
            Condition::LightSlippery => (0.5, 0.5),
        };
        DomainScales { mass_scale: m, friction_scale: f }
    }
}
