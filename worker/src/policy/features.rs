//! Fixed input features a policy may compute from its observation before the
//! normaliser: functions of the 48-D observation alone, so a policy with features
//! still consumes exactly the observation every caller already writes.
//!
//! Why: the push expert's action depends on the object-frame geometry (the yaw
//! error, where the target and the gripper lie seen from the object). In the raw
//! layout those are products of entries of two rotation matrices and positions,
//! which a small MLP approximates coarsely; cloning fails mainly on turning the
//! object (`results/policy/bc-variants/README.md`). [`Features::PushRelative`]
//! hands the network those quantities directly.

use std::fmt;
use std::str::FromStr;

use nalgebra::{Rotation2, Vector3};

/// Which features are appended to the observation. In config files and reports
/// it is its name: `"none"`, `"push-relative-14"` or `"push-relative-13"` (an unknown
/// name is a parse error).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Features {
    /// The observation as it is.
    #[default]
    None,
    /// [`push_relative`]'s 14 numbers after the 48-D push observation.
    PushRelative,
    /// The first 13 of them: the object-frame geometry without the scripted
    /// expert's own steering term (feature 13), to measure what that term is worth.
    PushRelativeNoSteering,
}

/// Number of numbers [`push_relative`] writes.
pub const PUSH_RELATIVE_DIM: usize = 14;

impl Features {
    /// Numbers appended to each observation.
    pub fn extra_dim(self) -> usize {
        match self {
            Features::None => 0,
            Features::PushRelative => PUSH_RELATIVE_DIM,
            Features::PushRelativeNoSteering => PUSH_RELATIVE_DIM - 1,
        }
    }

    /// The observation size these features need (`None` works on any).
    pub fn obs_dim(self) -> Option<usize> {
        match self {
            Features::None => None,
            Features::PushRelative | Features::PushRelativeNoSteering => {
                Some(crate::task::push::observation::OBS_DIM)
            }
        }
    }

    /// The name in config files, reports and policy metadata.
    pub fn name(self) -> &'static str {
        match self {
            Features::None => "none",
            Features::PushRelative => "push-relative-14",
            Features::PushRelativeNoSteering => "push-relative-13",
        }
    }

    /// True for [`Features::None`] (policy files then omit the `features` record).
    pub fn is_none(&self) -> bool {
        *self == Features::None
    }

    /// Writes each row of `obs` (`batch x obs_dim`) followed by its features into
    /// `out` (`batch x (obs_dim + extra_dim)`).
    pub fn expand(self, obs: &[f32], obs_dim: usize, out: &mut [f32]) {
        let w = obs_dim + self.extra_dim();
        assert_eq!(obs.len() / obs_dim * w, out.len(), "Features::expand: output length");
        for (o, x) in obs.chunks_exact(obs_dim).zip(out.chunks_exact_mut(w)) {
            x[..obs_dim].copy_from_slice(o);
            match self {
                Features::None => {}
                Features::PushRelative => push_relative(o, &mut x[obs_dim..]),
                Features::PushRelativeNoSteering => {
                    let mut all = [0f32; PUSH_RELATIVE_DIM];
                    push_relative(o, &mut all);
                    x[obs_dim..].copy_from_slice(&all[..PUSH_RELATIVE_DIM - 1]);
                }
            }
        }
    }
}

impl fmt::Display for Features {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl TryFrom<String> for Features {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<Features> for String {
    fn from(f: Features) -> String {
        f.to_string()
    }
}

impl FromStr for Features {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(Features::None),
            "push-relative-14" => Ok(Features::PushRelative),
            "push-relative-13" => Ok(Features::PushRelativeNoSteering),
            other => Err(format!(
                "unknown policy features '{other}' (known: none, push-relative-14, push-relative-13)"
            )),
        }
    }
}

/// The object-frame push geometry of one 48-D observation
/// ([`crate::task::push::observation`]'s layout), in this order:
///
/// | k | feature |
/// |---|---|
/// | 0..3  | yaw error `e = yaw_target - yaw_object` wrapped to (-pi, pi], `sin e`, `cos e` |
/// | 3..5  | target minus object position in the object frame (x, y) |
/// | 5     | planar distance `r` from object to target |
/// | 6..8  | `(target - object) / max(r, 0.01)` in the object frame |
/// | 8..11 | gripper minus object in the object frame (x, y), and in height (z) |
/// | 11..13| gripper minus object along and across `d = (target - object) / max(r, 0.01)` (world) |
/// | 13    | `e / max(r, 0.05)`, clamped to +-20 (the expert's steering term) |
///
/// Yaws are read from the second rows of the rotation matrices
/// (`[sin yaw, cos yaw, 0]` for an upright body).
pub fn push_relative(obs: &[f32], out: &mut [f32]) {
    assert_eq!(out.len(), PUSH_RELATIVE_DIM);
    let o = |i: usize| obs[i] as f64;
    let v3 = |i: usize| Vector3::new(o(i), o(i + 1), o(i + 2));
    let (target, grip, obj) = (v3(0), v3(30), v3(45));
    let (st, ct) = (o(3), o(4));
    let (so, co) = (o(39), o(40));
    let e = (st * co - ct * so).atan2(ct * co + st * so);
    // world to object frame: the inverse of the object's yaw rotation (the yaw by atan2,
    // as the golden f64 reference in tests/shipped_policy.rs computes it)
    let to_obj_frame = Rotation2::new(so.atan2(co)).inverse();
    let rel_t = (target - obj).xy();
    let r = rel_t.x.hypot(rel_t.y);
    let d = rel_t / r.max(0.01);
    let rel_g = (grip - obj).xy();
    let t_obj = to_obj_frame * rel_t;
    let d_obj = to_obj_frame * d;
    let g_obj = to_obj_frame * rel_g;
    let vals = [
        e,
        e.sin(),
        e.cos(),
        t_obj.x,
        t_obj.y,
        r,
        d_obj.x,
        d_obj.y,
        g_obj.x,
        g_obj.y,
        grip.z - obj.z,
        rel_g.dot(&d),
        d.perp(&rel_g),
        (e / r.max(0.05)).clamp(-20.0, 20.0),
    ];
    for (y, v) in out.iter_mut().zip(vals) {
        *y = v as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::push::observation::{quat_to_mat, OBS_DIM};

    /// A 48-D observation with the object at `obj` turned by `yaw_o`, the target at
    /// `target` turned by `yaw_t` and the gripper at `grip` (other entries arbitrary).
    fn obs(obj: [f64; 3], yaw_o: f64, target: [f64; 3], yaw_t: f64, grip: [f64; 3]) -> Vec<f32> {
        let quat = |y: f64| [(y / 2.0).cos(), 0.0, 0.0, (y / 2.0).sin()];
        let mut v = vec![0.37f32; OBS_DIM];
        let mut put =
            |at: usize, vals: &[f64]| vals.iter().enumerate().for_each(|(k, &x)| v[at + k] = x as f32);
        put(0, &target);
        put(3, &quat_to_mat(&quat(yaw_t))[3..]);
        put(30, &grip);
        put(39, &quat_to_mat(&quat(yaw_o))[3..]);
        put(45, &obj);
        v
    }

    #[test]
    fn push_relative_matches_a_hand_computed_case() {
        // Object at (0.5, 0.1) turned by +90 deg, target 0.2 m further along world +x
        // turned by +120 deg, gripper 0.1 m behind the object along world -x, 5 cm up.
        let x =
            obs([0.5, 0.1, 0.05], 90f64.to_radians(), [0.7, 0.1, 0.05], 120f64.to_radians(), [0.4, 0.1, 0.1]);
        let mut f = [0f32; PUSH_RELATIVE_DIM];
        push_relative(&x, &mut f);
        let e = 30f64.to_radians();
        // world +x is the object frame's -y (the object's x axis points along world +y)
        let want = [e, e.sin(), e.cos(), 0.0, -0.2, 0.2, 0.0, -1.0, 0.0, 0.1, 0.05, -0.1, 0.0, e / 0.2];
        for (k, (&got, &w)) in f.iter().zip(&want).enumerate() {
            assert!((got as f64 - w).abs() < 1e-5, "feature {k}: got {got}, want {w}");
        }
    }

    #[test]
    fn without_steering_the_features_are_the_first_13() {
        let x =
            obs([0.5, 0.1, 0.05], 90f64.to_radians(), [0.7, 0.1, 0.05], 120f64.to_radians(), [0.4, 0.1, 0.1]);
        let (mut all, mut short) = (vec![0f32; OBS_DIM + 14], vec![0f32; OBS_DIM + 13]);
        Features::PushRelative.expand(&x, OBS_DIM, &mut all);
        Features::PushRelativeNoSteering.expand(&x, OBS_DIM, &mut short);
        assert_eq!(short[..], all[..OBS_DIM + 13]);
        assert_eq!("push-relative-13".parse::<Features>(), Ok(Features::PushRelativeNoSteering));
        assert_eq!(Features::PushRelativeNoSteering.extra_dim(), 13);
    }

    #[test]
    fn yaw_error_wraps_and_steering_term_is_bounded() {
        // object at +170 deg, target at -170 deg: the error is +20 deg, not -340
        let x = obs(
            [0.5, 0.0, 0.05],
            170f64.to_radians(),
            [0.5, 0.0, 0.05],
            (-170f64).to_radians(),
            [0.3, 0.0, 0.2],
        );
        let mut f = [0f32; PUSH_RELATIVE_DIM];
        push_relative(&x, &mut f);
        assert!((f[0] as f64 - 20f64.to_radians()).abs() < 1e-5, "{}", f[0]);
        // on the target: distance 0, direction 0, steering e / 0.05
        assert_eq!((f[5], f[6], f[7]), (0.0, 0.0, 0.0));
        assert!((f[13] as f64 - 20f64.to_radians() / 0.05).abs() < 1e-4);
    }

    #[test]
    fn expand_appends_features_row_by_row_and_names_round_trip() {
        let a = obs([0.5, 0.1, 0.05], 0.3, [0.6, 0.0, 0.05], -0.2, [0.4, 0.2, 0.2]);
        let b = obs([0.4, -0.1, 0.05], -0.5, [0.5, 0.1, 0.05], 0.4, [0.5, 0.0, 0.1]);
        let both: Vec<f32> = a.iter().chain(&b).copied().collect();
        let w = OBS_DIM + PUSH_RELATIVE_DIM;
        let mut out = vec![0f32; 2 * w];
        Features::PushRelative.expand(&both, OBS_DIM, &mut out);
        let mut fb = [0f32; PUSH_RELATIVE_DIM];
        push_relative(&b, &mut fb);
        assert_eq!(&out[..OBS_DIM], &a[..]);
        assert_eq!(&out[w..w + OBS_DIM], &b[..]);
        assert_eq!(&out[w + OBS_DIM..], &fb[..]);
        for f in [Features::None, Features::PushRelative] {
            assert_eq!(f.name().parse::<Features>().unwrap(), f);
            assert_eq!(f.to_string().parse::<Features>().unwrap(), f);
        }
        assert!("push-relative".parse::<Features>().unwrap_err().contains("unknown policy features"));
        // in config files and reports: by name, unknown names refused
        #[derive(Debug, serde::Deserialize, serde::Serialize)]
        struct Cfg {
            features: Features,
        }
        let c: Cfg = serde_json::from_str(r#"{"features": "push-relative-14"}"#).unwrap();
        assert_eq!(c.features, Features::PushRelative);
        assert_eq!(
            serde_json::to_string(&Cfg { features: Features::None }).unwrap(),
            r#"{"features":"none"}"#
        );
        let e = serde_json::from_str::<Cfg>(r#"{"features": "push-relative-7"}"#).unwrap_err().to_string();
        assert!(e.contains("unknown policy features 'push-relative-7'"), "{e}");
    }
}
