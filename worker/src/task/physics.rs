//! How the arm's gravity is compensated, and with which integrator.
//!
//! * [`Physics::EulerBias`]: the scene as written (semi-implicit Euler) and the
//!   environment's compensation: every physics step is split into `mj_step1`,
//!   `qfrc_applied = qfrc_bias` on the arm dofs (gravity, Coriolis, centrifugal),
//!   `mj_step2`. The only choice on MuJoCo 2.2.2, which has no `gravcomp`.
//! * [`Physics::ImplicitGravcomp`]: as MuJoCo Playground has it (MuJoCo 3+): the
//!   `implicitfast` integrator and `gravcomp="1"` on the arm links and the gripper,
//!   applied while the scene compiles; the environment adds nothing. The default
//!   on MuJoCo 4.
//!
//! `PGCEM_PHYSICS=euler-bias` (or `implicitfast-gravcomp`) picks one explicitly,
//! e.g. to compare the two engines like for like. Planner and workers must agree:
//! the label is part of [`crate::engine`], which the handshake compares.

use std::fmt;
use std::str::FromStr;

use crate::mujoco::{engine, MjError, Model, ObjType, SceneEdits};

/// The environment variable that selects the physics.
pub const PHYSICS_ENV: &str = "PGCEM_PHYSICS";

/// The bodies MuJoCo Playground compensates: the arm links and the gripper.
pub const COMPENSATED_BODIES: [&str; 9] =
    ["link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "gripper"];

/// Integrator and gravity compensation of the push scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Physics {
    /// Euler, compensation by the environment from `qfrc_bias`.
    EulerBias,
    /// `implicitfast` and body `gravcomp` (MuJoCo 4 only).
    ImplicitGravcomp,
}

impl Physics {
    pub const ALL: [Physics; 2] = [Physics::EulerBias, Physics::ImplicitGravcomp];

    /// The default of this build's engine.
    pub fn engine_default() -> Physics {
        if engine::SCENE_EDITS {
            Physics::ImplicitGravcomp
        } else {
            Physics::EulerBias
        }
    }

    /// `$PGCEM_PHYSICS` if set, else [`Physics::engine_default`].
    pub fn selected() -> Result<Physics, MjError> {
        let physics = match std::env::var(PHYSICS_ENV) {
            Ok(text) if !text.is_empty() => {
                text.parse().map_err(|e: String| MjError::Model(format!("{PHYSICS_ENV}: {e}")))?
            }
            _ => Physics::engine_default(),
        };
        if !physics.available() {
            return Err(MjError::Unsupported { what: format!("{PHYSICS_ENV}={physics}") });
        }
        Ok(physics)
    }

    /// Whether this build's engine can run it.
    pub fn available(self) -> bool {
        self == Physics::EulerBias || engine::SCENE_EDITS
    }

    /// The physics modes this build's engine can run.
    pub fn available_modes() -> Vec<Physics> {
        Physics::ALL.into_iter().filter(|p| p.available()).collect()
    }

    /// Short name, as `PGCEM_PHYSICS` takes it.
    pub fn label(self) -> &'static str {
        match self {
            Physics::EulerBias => "euler-bias",
            Physics::ImplicitGravcomp => "implicitfast-gravcomp",
        }
    }

    /// Whether the environment applies `qfrc_bias` to the arm every physics step.
    pub fn manual_compensation(self) -> bool {
        self == Physics::EulerBias
    }

    /// What to change while compiling the scene file.
    pub fn scene_edits(self) -> SceneEdits<'static> {
        match self {
            Physics::EulerBias => SceneEdits::NONE,
            Physics::ImplicitGravcomp => {
                SceneEdits { implicitfast: true, gravcomp_bodies: &COMPENSATED_BODIES }
            }
        }
    }

    /// Checks that a compiled model has exactly this physics' integrator and
    /// compensation (a user scene could carry its own `gravcomp`).
    pub fn check(self, model: &Model) -> Result<(), MjError> {
        let want = if self == Physics::ImplicitGravcomp { 1.0 } else { 0.0 };
        for name in COMPENSATED_BODIES {
            let b = model.id(ObjType::Body, name)?;
            if model.body_gravcomp(b) != want {
                return Err(MjError::Model(format!(
                    "physics {self}: body '{name}' has gravcomp {}, expected {want}",
                    model.body_gravcomp(b)
                )));
            }
        }
        if model.is_implicitfast() != (self == Physics::ImplicitGravcomp) {
            return Err(MjError::Model(format!("physics {self}: the scene's integrator does not match")));
        }
        Ok(())
    }
}

impl fmt::Display for Physics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.label())
    }
}

impl FromStr for Physics {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Physics::ALL.into_iter().find(|p| p.label() == s).ok_or_else(|| {
            format!("unknown physics '{s}' (known: {}, {})", Physics::EulerBias, Physics::ImplicitGravcomp)
        })
    }
}
