//! A scripted push expert: a small state machine over the poses that drives the
//! task-space pusher ([`action_toward`]). It is not part of the paper; it gives
//! demonstrations for the behaviour-cloning warm start of the RL prior.
//!
//! Phases: lift to a safe height, move above a pre-contact point behind the
//! object, descend, push (re-planning when the gripper is no longer behind the
//! object), and back off and hold once the object is on the target.
//!
//! Two kinds of push, both along a direction `d` at a lateral offset `s` from the
//! object centre (the offset is measured along `n = z x d`, to the left of `d`):
//! * translate: `d = unit(p_tar - p_obj)`, `s = -k_yaw * yaw_error / max(distance, d_min)` (a force along `d`
//!   applied at `s n` gives the torque `-s` about z, so the object turns toward the
//!   target yaw while it travels);
//! * rotate (object near the target, yaw not): push one of the long faces along its
//!   inward normal near a corner, which turns the object at less travel per radian
//!   (measured on the prism: about 0.2 m/rad); the translating push that follows
//!   brings it back while turning it further.
//!
//! The pusher is the closed gripper's housing (radius 0.04 m), low on the object's side.
//!
//! **Reactive mode** ([`ExpertConfig::reactive`]): the phase and the push are
//! re-derived from the current poses before every step ([`PushExpert::infer_from_state`]),
//! so the action is a function of the state alone (the observation shows all it
//! uses). The hysteresis the state machine kept in memory is read off the gripper
//! instead: a gripper low behind the object on a push line is pushing, one clear of
//! the object at the holding point is holding. A clone of a Markov expert sees
//! consistent labels on the states it reaches itself, which DAgger needs.
//!
//! `worker/tests/expert.rs` checks it against doing nothing;
//! `cargo run --release -p pgcem-worker --example expert_report` prints its success
//! rate on seeded episodes ([`run_episode`]).

use std::sync::Arc;

use nalgebra::{Rotation2, Vector2, Vector3};

use super::cost::{is_success, orientation_error, position_error, PoseState};
use super::sampling::EpisodeInit;
use super::scripted::{action_toward, PusherGains};
use super::sim::PushSim;
use super::PushModel;
use super::ACTION_DIM;
use crate::assets::ObjectSpec;

/// The final state of one scripted episode, against the paper's success test.
#[derive(Clone, Copy, Debug)]
pub struct EpisodeOutcome {
    /// Planar object-to-target distance (m).
    pub pos_err: f64,
    pub ori_err_deg: f64,
    /// [`is_success`] at the last state, and no step diverged.
    pub success: bool,
}

/// Runs `steps` control steps from `init` driven by a fresh [`PushExpert`] with `cfg`
/// (`None`: zero action, i.e. doing nothing) and scores the final state. A diverged
/// step ends the episode as a failure.
pub fn run_episode(
    pm: &Arc<PushModel>,
    init: &EpisodeInit,
    cfg: Option<ExpertConfig>,
    steps: usize,
) -> EpisodeOutcome {
    let mut sim = PushSim::new(pm.clone());
    sim.reset(init);
    let mut expert = cfg.map(PushExpert::new);
    for _ in 0..steps {
        let a = match expert.as_mut() {
            Some(e) => e.action(&mut sim),
            None => [0.0; ACTION_DIM],
        };
        if !sim.step(&a) {
            break;
        }
    }
    let p = sim.poses();
    EpisodeOutcome {
        pos_err: position_error(&p),
        ori_err_deg: orientation_error(&p.obj_quat, &p.target_quat).to_degrees(),
        success: is_success(&p) && !sim.has_diverged(),
    }
}

/// Settings of the [`PushExpert`]. Lengths in metres, angles in radians.
#[derive(Clone, Copy, Debug)]
pub struct ExpertConfig {
    /// Planar half-extents of the object's bounding box in its own frame (x, y),
    /// and the box's centre in that frame.
    pub half_extents: Vector2<f64>,
    pub box_centre: Vector2<f64>,
    /// Pinch-point height for moving over the object, and for pushing. The closed
    /// gripper's widest low part is its housing (radius 0.04 m, lowest sphere centre
    /// 0.055 m above the pinch point): pushes run low enough for that sphere to meet
    /// the object's side rather than ride on its top edge, so the housing is the pusher.
    pub z_safe: f64,
    pub z_push: f64,
    /// Gap between the object's surface and the pre-contact point.
    pub approach_margin: f64,
    /// Radius of the part that touches the object (the housing).
    pub pusher_radius: f64,
    /// How far beyond the contact point the push target lies (sets the push force).
    pub push_lead: f64,
    /// Translating pushes use the lateral offset `yaw_gain * yaw_error / max(distance,
    /// min_distance)` (m^2/rad: the less way is left, the more each metre must turn),
    /// bounded by a fraction of the face half-length.
    pub yaw_gain: f64,
    pub min_distance: f64,
    pub max_offset_frac: f64,
    /// Offset of rotating pushes as a fraction of the face half-length.
    pub rotate_offset_frac: f64,
    /// Re-plan when the push direction turned by more than this, or the gripper is
    /// this far off its contact line.
    pub replan_angle: f64,
    pub lateral_tol: f64,
    /// Goal tolerances (tighter than the paper's 0.05 m / 15 deg) and the errors at
    /// which a holding expert re-engages.
    pub pos_tol: f64,
    pub yaw_tol: f64,
    /// Below this position error a large yaw error is fixed by rotating pushes.
    pub rotate_radius: f64,
    pub reengage_pos: f64,
    pub reengage_yaw: f64,
    /// Largest step of the commanded point away from the gripper (a moving carrot).
    pub max_step: f64,
    pub gains: PusherGains,
    /// Re-derive the phase from the state at every step (see the module doc).
    pub reactive: bool,
    /// Pushes ease off near their goal: the push lead is scaled by
    /// `min(1, error / slow_down)` (position error in m for translating pushes, yaw
    /// error in rad for rotating ones); 0 turns it off. A push that fades out as the
    /// goal nears is easier to clone than one that stops by a switch.
    pub slow_down_pos: f64,
    pub slow_down_yaw: f64,
}

impl ExpertConfig {
    /// Defaults for an object with planar half-extents `half_extents` and height `height`.
    pub fn new(half_extents: Vector2<f64>, height: f64) -> ExpertConfig {
        ExpertConfig {
            half_extents,
            box_centre: Vector2::zeros(),
            z_safe: height + 0.06,
            z_push: (height - 0.06).max(0.02),
            approach_margin: 0.03,
            pusher_radius: 0.04,
            push_lead: 0.02,
            yaw_gain: 0.016,
            min_distance: 0.05,
            max_offset_frac: 0.6,
            rotate_offset_frac: 0.7,
            replan_angle: 30f64.to_radians(),
            lateral_tol: 0.05,
            pos_tol: 0.02,
            yaw_tol: 6f64.to_radians(),
            rotate_radius: 0.03,
            reengage_pos: 0.035,
            reengage_yaw: 11f64.to_radians(),
            max_step: 0.06,
            gains: PusherGains::default(),
            reactive: false,
            slow_down_pos: 0.0,
            slow_down_yaw: 0.0,
        }
    }

    /// Defaults for a shipped object (the bounding box of its geoms; for a user file
    /// the prism's, which the caller can override).
    pub fn for_object(object: &ObjectSpec) -> ExpertConfig {
        match object {
            ObjectSpec::Prism | ObjectSpec::Path(_) => {
                ExpertConfig::new(Vector2::new(0.07553, 0.11482), 0.10146)
            }
            ObjectSpec::Cube => ExpertConfig::new(Vector2::new(0.05, 0.05), 0.1),
            // bar y in [0.015, 0.075], stem y in [-0.135, 0.015]
            ObjectSpec::TBlock => ExpertConfig {
                box_centre: Vector2::new(0.0, -0.03),
                ..ExpertConfig::new(Vector2::new(0.12, 0.105), 0.08)
            },
        }
    }
}

/// Which push the expert is executing.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Push {
    /// Toward the target, the lateral offset steering the yaw.
    Translate,
    /// Along d = the inward normal of the face with outward normal `normal` (object
    /// frame), at lateral offset `offset` along `z x d`.
    Rotate { normal: Vector2<f64>, offset: f64 },
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Lift,
    Approach,
    Descend,
    Contact,
    Hold,
}

/// The scripted push expert (one per episode: [`PushExpert::reset`] between episodes).
#[derive(Clone, Debug)]
pub struct PushExpert {
    pub cfg: ExpertConfig,
    phase: Phase,
    /// Control steps spent in the current phase.
    phase_steps: usize,
    push: Push,
    /// World push direction when the current push was planned.
    planned_dir: Vector2<f64>,
}

impl PushExpert {
    pub fn new(cfg: ExpertConfig) -> PushExpert {
        PushExpert {
            cfg,
            phase: Phase::Lift,
            phase_steps: 0,
            push: Push::Translate,
            planned_dir: Vector2::x(),
        }
    }

    /// Forgets the current plan (start of an episode).
    pub fn reset(&mut self) {
        self.phase = Phase::Lift;
        self.phase_steps = 0;
        self.push = Push::Translate;
    }

    /// Name of the current phase (for logs).
    pub fn phase_name(&self) -> &'static str {
        match self.phase {
            Phase::Lift => "lift",
            Phase::Approach => "approach",
            Phase::Descend => "descend",
            Phase::Contact if matches!(self.push, Push::Translate) => "push",
            Phase::Contact => "rotate",
            Phase::Hold => "hold",
        }
    }

    /// True while the expert believes the task is done and holds still.
    pub fn holding(&self) -> bool {
        self.phase == Phase::Hold
    }

    /// The normalised joint action for the current state of `sim`.
    pub fn action(&mut self, sim: &mut PushSim) -> [f64; ACTION_DIM] {
        let p = sim.poses();
        if self.cfg.reactive {
            self.infer_from_state(&p);
        }
        let before = self.phase;
        let target = self.next_target(&p);
        self.phase_steps = if self.phase == before { self.phase_steps + 1 } else { 0 };
        let g = Vector3::from(p.grip_pos);
        let mut step = target - g;
        let n = step.norm();
        if n > self.cfg.max_step {
            step *= self.cfg.max_step / n;
        }
        action_toward(sim, (g + step).into(), &self.cfg.gains)
    }

    /// Advances the state machine and returns the gripper's goal point.
    fn next_target(&mut self, p: &PoseState) -> Vector3<f64> {
        let c = self.cfg;
        let e_pos = position_error(p);
        let e_yaw = yaw_error(p);
        let g = Vector3::from(p.grip_pos);
        // 2 cm back from the gripper against the push direction `d`, at the safe height
        let back_off = |d: Vector2<f64>| (g.xy() - 0.02 * d).push(c.z_safe);
        match self.phase {
            Phase::Hold => {
                if e_pos > c.reengage_pos || e_yaw.abs() > c.reengage_yaw {
                    self.phase = Phase::Lift;
                }
                return hold_point(&c, p);
            }
            Phase::Lift => {
                if g.z > c.z_safe - 0.03 {
                    self.plan(p, e_pos, e_yaw);
                    if self.phase == Phase::Hold {
                        return hold_point(&c, p);
                    }
                } else {
                    return back_off(self.planned_dir);
                }
            }
            _ => {}
        }
        let (d, s) = self.push_line(p, e_yaw);
        let contact = contact_point(&c, p, d, s);
        let pre = pre_contact_point(&c, p, d, s);
        match self.phase {
            Phase::Approach => {
                if planar_norm(pre - g.xy()) < 0.015 {
                    self.phase = Phase::Descend;
                }
                pre.push(c.z_safe)
            }
            Phase::Descend => {
                // the pinch point may stall a little above z_push: go on after 0.6 s
                if g.z < c.z_push + 0.025 || self.phase_steps > 30 {
                    self.phase = Phase::Contact;
                }
                pre.push(c.z_push)
            }
            _ => {
                if self.push_finished(e_pos, e_yaw) || self.lost_contact(p, d, contact) {
                    self.phase = Phase::Lift;
                    return back_off(d);
                }
                let lead = c.push_lead * self.push_strength(e_pos, e_yaw) - c.pusher_radius;
                (contact.xy() + lead * d).push(c.z_push)
            }
        }
    }

    /// Reactive mode: sets the phase and the push from the poses alone.
    ///
    /// * holding: within the goal tolerances, or within the re-engage tolerances
    ///   with the gripper near the holding point;
    /// * the push: a rotating push while the gripper sits on one that is not
    ///   finished, else the one `PushExpert::plan` would choose;
    /// * the phase, from the gripper against that push's line: low and behind the
    ///   object on the line -> contact; over the pre-contact point -> descend; low
    ///   elsewhere -> lift; high elsewhere -> approach.
    pub fn infer_from_state(&mut self, p: &PoseState) {
        let c = self.cfg;
        let e_pos = position_error(p);
        let e_yaw = yaw_error(p);
        let g = Vector3::from(p.grip_pos);
        let hold = hold_point(&c, p);
        let at_hold = planar_norm(hold.xy() - g.xy()) < 0.03 && g.z > c.z_safe - 0.03;
        let within = |pos: f64, yaw: f64| e_pos < pos && e_yaw.abs() < yaw;
        if within(c.pos_tol, c.yaw_tol) || (at_hold && within(c.reengage_pos, c.reengage_yaw)) {
            self.phase = Phase::Hold;
            return;
        }
        let low = g.z < c.z_safe - 0.03;
        let pushing_on = |e: &PushExpert, push: Push| low && e.pushing_on(p, push, e_pos, e_yaw);
        let wants_rotation = e_pos < c.rotate_radius && e_yaw.abs() >= c.yaw_tol;
        let ongoing_rotation = rotating_pushes(&c, p, e_yaw)
            .into_iter()
            .map(|(_, push)| push)
            .find(|&push| pushing_on(self, push));
        self.push = match ongoing_rotation {
            Some(push) => push,
            None if wants_rotation => rotating_push(&c, p, e_yaw),
            None => Push::Translate,
        };
        let (d, s) = self.push_line(p, e_yaw);
        self.planned_dir = d;
        let pre = pre_contact_point(&c, p, d, s);
        let off_pre = planar_norm(pre - g.xy());
        self.phase = if pushing_on(self, self.push) {
            Phase::Contact
        } else if off_pre < if low { 0.035 } else { 0.025 } {
            Phase::Descend
        } else if low {
            Phase::Lift
        } else {
            Phase::Approach
        };
    }

    /// The gripper is at push height on `push`'s line behind the object, and that
    /// push is not finished.
    fn pushing_on(&self, p: &PoseState, push: Push, e_pos: f64, e_yaw: f64) -> bool {
        let mut e = PushExpert { push, ..self.clone() };
        let (d, s) = e.push_line(p, e_yaw);
        e.planned_dir = d;
        p.grip_pos[2] < self.cfg.z_push + 0.04
            && !e.push_finished(e_pos, e_yaw)
            && !e.lost_contact(p, d, contact_point(&self.cfg, p, d, s))
    }

    /// Chooses the next push (or holding) from the errors.
    fn plan(&mut self, p: &PoseState, e_pos: f64, e_yaw: f64) {
        let c = self.cfg;
        if e_pos < c.pos_tol && e_yaw.abs() < c.yaw_tol {
            self.phase = Phase::Hold;
            return;
        }
        self.push = if e_pos < c.rotate_radius && e_yaw.abs() >= c.yaw_tol {
            rotating_push(&c, p, e_yaw)
        } else {
            Push::Translate
        };
        self.planned_dir = self.push_line(p, e_yaw).0;
        self.phase = Phase::Approach;
    }

    /// Fraction of the full push lead for the current push (see [`ExpertConfig::slow_down_pos`]).
    fn push_strength(&self, e_pos: f64, e_yaw: f64) -> f64 {
        let (e, scale) = match self.push {
            Push::Translate => (e_pos, self.cfg.slow_down_pos),
            Push::Rotate { .. } => (e_yaw.abs(), self.cfg.slow_down_yaw),
        };
        if scale > 0.0 {
            (e / scale).min(1.0)
        } else {
            1.0
        }
    }

    /// A push ends when its goal is reached (the next plan takes over).
    fn push_finished(&self, e_pos: f64, e_yaw: f64) -> bool {
        let c = self.cfg;
        match self.push {
            Push::Translate => e_pos < c.pos_tol,
            Push::Rotate { .. } => e_yaw.abs() < c.yaw_tol || e_pos > 2.0 * c.rotate_radius,
        }
    }

    /// The gripper is no longer behind the object on its push line.
    fn lost_contact(&self, p: &PoseState, d: Vector2<f64>, contact: Vector3<f64>) -> bool {
        let c = self.cfg;
        let n = perp(d);
        // gripper relative to the contact point and to the object's centre
        let g = planar(&p.grip_pos);
        let rel = g - contact.xy();
        let rel_o = g - geometric_centre(&c, p);
        let turned = d.dot(&self.planned_dir) < c.replan_angle.cos();
        let off_line = rel.dot(&n).abs() > c.lateral_tol;
        let off_side = rel_o.dot(&n).abs() > 0.85 * face_half_length(&c, p, d);
        let passed = rel.dot(&d) > 0.0;
        let too_far = -rel_o.dot(&d) > radius(&c, p, d) + c.pusher_radius + c.approach_margin + 0.03;
        turned || off_line || off_side || passed || too_far
    }

    /// World push direction and lateral offset of the current push.
    fn push_line(&self, p: &PoseState, e_yaw: f64) -> (Vector2<f64>, f64) {
        let c = self.cfg;
        match self.push {
            Push::Translate => {
                let d = planar_unit(&p.target_pos, &p.obj_pos);
                let lim = c.max_offset_frac * face_half_length(&c, p, d);
                let s = -c.yaw_gain * e_yaw / position_error(p).max(c.min_distance);
                (d, s.clamp(-lim, lim))
            }
            Push::Rotate { normal, offset } => (-(object_rotation(p) * normal), offset),
        }
    }
}

/// A rotating push for yaw error `e_yaw`: one of the two faces along the object's
/// longer axis (both for a square), the one whose push carries the object toward
/// the target or, when it is on the target, away from the robot; the offset sign
/// turns the object toward the target yaw (torque = -offset for a unit push).
fn rotating_push(c: &ExpertConfig, p: &PoseState, e_yaw: f64) -> Push {
    rotating_pushes(c, p, e_yaw)
        .into_iter()
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map_or(Push::Translate, |(_, push)| push)
}

/// Every candidate of [`rotating_push`] with its score.
fn rotating_pushes(c: &ExpertConfig, p: &PoseState, e_yaw: f64) -> Vec<(f64, Push)> {
    let rot = object_rotation(p);
    let to_target = planar_unit(&p.target_pos, &p.obj_pos);
    let away = planar_unit(&p.obj_pos, &[0.0; 3]);
    let (hx, hy) = (c.half_extents.x, c.half_extents.y);
    let (x, y) = (Vector2::x(), Vector2::y());
    let axes: &[Vector2<f64>] = if hx < hy - 1e-6 {
        &[x]
    } else if hy < hx - 1e-6 {
        &[y]
    } else {
        &[x, y]
    };
    let mut out = Vec::with_capacity(4);
    for &a in axes {
        for sign in [1.0, -1.0] {
            let normal = sign * a;
            let dir = -(rot * normal);
            let score = dir.dot(&to_target) * position_error(p) / c.rotate_radius + dir.dot(&away);
            let half_len = if a.x != 0.0 { hy } else { hx };
            let offset = -e_yaw.signum() * c.rotate_offset_frac * half_len;
            out.push((score, Push::Rotate { normal, offset }));
        }
    }
    out
}

/// Where the gripper waits once the task is done: at the safe height, 8 cm out
/// from the object's side that faces the robot.
fn hold_point(c: &ExpertConfig, p: &PoseState) -> Vector3<f64> {
    let away = planar_unit(&p.obj_pos, &[0.0; 3]);
    let r = radius(c, p, away) + 0.08;
    (geometric_centre(c, p) - r * away).push(c.z_safe)
}

/// Where a push along `d` at lateral offset `s` starts: on the push line, clear of
/// the object's whole extent along `d` (planar).
fn pre_contact_point(c: &ExpertConfig, p: &PoseState, d: Vector2<f64>, s: f64) -> Vector2<f64> {
    let back = radius(c, p, d) + c.pusher_radius + c.approach_margin;
    geometric_centre(c, p) + s * perp(d) - back * d
}

/// The point on the object's boundary where the line `p_obj + s n + t d` (n = z x d)
/// leaves it backwards (smallest t), at push height; `d` is a world unit vector.
fn contact_point(c: &ExpertConfig, p: &PoseState, d: Vector2<f64>, s: f64) -> Vector3<f64> {
    let to_object = object_rotation(p).inverse();
    let n = perp(d);
    // ray from the offset point going backwards (-d), in the object frame
    let o = to_object * (s * n);
    let r = to_object * -d;
    let mut t_exit = f64::INFINITY;
    for k in 0..2 {
        if r[k].abs() > 1e-9 {
            t_exit = t_exit.min((r[k].signum() * c.half_extents[k] - o[k]) / r[k]);
        }
    }
    let t = t_exit.max(0.0);
    (geometric_centre(c, p) + s * n - t * d).push(c.z_push)
}

/// World position of the centre of the object's bounding box.
fn geometric_centre(c: &ExpertConfig, p: &PoseState) -> Vector2<f64> {
    planar(&p.obj_pos) + object_rotation(p) * c.box_centre
}

/// Half-length of the object's support along `d` plus a clearance: how far a point
/// along `d` from the centre must be to be clear of the object.
fn radius(c: &ExpertConfig, p: &PoseState, d: Vector2<f64>) -> f64 {
    c.half_extents.dot(&(object_rotation(p).inverse() * d).abs())
}

/// Half-length of the object's extent across a push along `d` (the width of its shadow).
fn face_half_length(c: &ExpertConfig, p: &PoseState, d: Vector2<f64>) -> f64 {
    radius(c, p, perp(d))
}

/// The object's planar orientation: its yaw as a rotation of the plane (object frame
/// to world; `.inverse()` maps world vectors into the object frame).
fn object_rotation(p: &PoseState) -> Rotation2<f64> {
    Rotation2::new(yaw_of(&p.obj_quat))
}

/// Yaw (rad) of a unit quaternion w x y z about the world z axis: the first angle of
/// its z-y-x (yaw, pitch, roll) decomposition, `atan2(R[1,0], R[0,0])` of its
/// rotation matrix `R` written out. Kept in closed form rather than
/// `UnitQuaternion::euler_angles`, which builds `R` with `R[0,0] = w^2 + x^2 - y^2 - z^2`
/// (a different rounding of the same value) and returns yaw 0 at pitch +-90 deg.
pub fn yaw_of(q: &[f64; 4]) -> f64 {
    (2.0 * (q[0] * q[3] + q[1] * q[2])).atan2(1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
}

/// Signed yaw error target - object, wrapped to (-pi, pi]; its magnitude is the
/// task's orientation error when the object is upright.
pub fn yaw_error(p: &PoseState) -> f64 {
    let e = yaw_of(&p.target_quat) - yaw_of(&p.obj_quat);
    (e + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// The unit vector from `from` to `to` in the plane (x when they coincide).
fn planar_unit(to: &[f64; 3], from: &[f64; 3]) -> Vector2<f64> {
    let v = planar(to) - planar(from);
    let n = planar_norm(v);
    if n < 1e-9 {
        Vector2::x()
    } else {
        v / n
    }
}

/// The planar (x, y) part of a world point.
fn planar(v: &[f64; 3]) -> Vector2<f64> {
    Vector2::new(v[0], v[1])
}

/// Length of a planar vector by `hypot`, as the expert's directions and distances have
/// always been measured: `Vector2::norm` (square root of the sum of squares) rounds
/// differently in the last bit, which a closed-loop episode amplifies.
fn planar_norm(v: Vector2<f64>) -> f64 {
    v.x.hypot(v.y)
}

/// `d` turned by +90 deg about z (`z x d`): exact, unlike `Rotation2::new(FRAC_PI_2) * d`.
fn perp(d: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-d.y, d.x)
}

impl crate::task::plant::Expert<PushModel> for PushExpert {
    fn action(&mut self, sim: &mut PushSim, out: &mut [f64]) {
        out.copy_from_slice(&PushExpert::action(self, sim));
    }
}
