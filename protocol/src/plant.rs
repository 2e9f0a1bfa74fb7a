//! The plant interface: the messages between a wall-clock planner and a plant that
//! runs in another process or on another host (`pgcem episode --clock wall --plant
//! zenoh`), in a layout any language can read with a struct unpacker: fixed
//! little-endian fields, no self-describing encoding. `deploy/plant.py` is an
//! independent reader and writer of it; `docs/realtime.md` has the same tables.
//!
//! Every message starts with the 8-byte header `magic "PGPL" | version u16 | kind u8 | 0u8`,
//! then its body; `f64` and `u64` are little-endian, arrays are preceded by their
//! length (u32) unless their length is given earlier in the message.
//!
//! | kind | message | from -> to | body |
//! |---|---|---|---|
//! | 1 | [`PlantSetup`] | planner -> plant | task (u16 length + UTF-8), steps u64, control period f64 (s), nq u32, nv u32, qpos f64 x nq, qvel f64 x nv, target position f64 x 3, target quaternion f64 x 4 (w, x, y, z) |
//! | 2 | [`PlantState`] | plant -> planner | step u64, time f64 (s, plant clock), nq u32, nv u32, qpos f64 x nq, qvel f64 x nv, applied plan i64 (-1: none, a hold), index in it u32 |
//! | 3 | [`PlantPlan`] | planner -> plant | plan id u64, first step u64, its time f64 (s), action length u32, steps u32, actions f64 x (steps x action length), row-major |
//!
//! A state is the plant's measurement at step `step` (time `step x period` after
//! the episode's start), before the action of that step is applied, and it says
//! which plan's action (and its index) the plant applies from it. A plan's row i
//! is the action for step `first + i`; a newer plan replaces an older one from its
//! first step on; where no plan covers a step the plant applies zero (the task's
//! rest command).

use thiserror::Error;

/// First bytes of every plant message.
pub const PLANT_MAGIC: [u8; 4] = *b"PGPL";
/// Version of the plant messages' layout. A change of any table row above bumps it.
pub const PLANT_VERSION: u16 = 1;

const KIND_SETUP: u8 = 1;
const KIND_STATE: u8 = 2;
const KIND_PLAN: u8 = 3;

/// A plant message that cannot be read.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum PlantWireError {
    #[error("not a plant message (its first bytes are not PGPL)")]
    Magic,
    #[error("plant message version {found}, this build speaks version {PLANT_VERSION}")]
    Version { found: u16 },
    #[error("a plant message of kind {found} where kind {expected} ({what}) was expected")]
    Kind { found: u8, expected: u8, what: &'static str },
    #[error("a {what} message ends early ({len} bytes)")]
    Short { what: &'static str, len: usize },
    #[error("a {what} message has {extra} bytes after its end")]
    Trailing { what: &'static str, extra: usize },
    #[error("a {what} message is malformed: {reason}")]
    Malformed { what: &'static str, reason: String },
}

/// The episode a plant is to run: sent by the planner until the plant's first state arrives.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantSetup {
    /// The task's name (`push`, `pusht`): a plant of another task refuses it.
    pub task: String,
    /// Control steps of the episode.
    pub steps: u64,
    /// Control period (s).
    pub control_dt: f64,
    /// The initial generalised positions and velocities of the task's model.
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
    /// The target pose (position, quaternion w x y z).
    pub target_pos: [f64; 3],
    pub target_quat: [f64; 4],
}

/// The plant's measurement at a control step.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantState {
    pub step: u64,
    /// Plant time (s) since the episode's start.
    pub t_s: f64,
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
    /// The plan whose action the plant applies from this state, and its row; `None`: a hold.
    pub applied: Option<(u64, u32)>,
}

/// A plan's time-indexed actions.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantPlan {
    pub id: u64,
    pub first_step: u64,
    /// Plant time (s) at which the first action applies (`first_step x period`).
    pub first_t_s: f64,
    pub action_dim: u32,
    /// `steps x action_dim` actions, row-major.
    pub actions: Vec<f64>,
}

struct Writer(Vec<u8>);

impl Writer {
    fn new(kind: u8) -> Self {
        let mut w = Writer(Vec::with_capacity(256));
        w.0.extend_from_slice(&PLANT_MAGIC);
        w.0.extend_from_slice(&PLANT_VERSION.to_le_bytes());
        w.0.extend_from_slice(&[kind, 0]);
        w
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn i64(&mut self, v: i64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    fn len32(&mut self, n: usize) {
        self.u32(u32::try_from(n).expect("a plant message array fits u32"));
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
    what: &'static str,
}

impl<'a> Reader<'a> {
    /// Checks the header and positions the reader at the body.
    fn new(bytes: &'a [u8], kind: u8, what: &'static str) -> Result<Self, PlantWireError> {
        if bytes.len() < 4 || bytes[..4] != PLANT_MAGIC {
            return Err(PlantWireError::Magic);
        }
        if bytes.len() < 8 {
            return Err(PlantWireError::Short { what, len: bytes.len() });
        }
        let found = u16::from_le_bytes([bytes[4], bytes[5]]);
        if found != PLANT_VERSION {
            return Err(PlantWireError::Version { found });
        }
        if bytes[6] != kind {
            return Err(PlantWireError::Kind { found: bytes[6], expected: kind, what });
        }
        Ok(Reader { bytes, at: 8, what })
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], PlantWireError> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len());
        let end = end.ok_or(PlantWireError::Short { what: self.what, len: self.bytes.len() })?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u16(&mut self) -> Result<u16, PlantWireError> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().expect("2 bytes")))
    }
    fn u32(&mut self) -> Result<u32, PlantWireError> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }
    fn u64(&mut self) -> Result<u64, PlantWireError> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }
    fn i64(&mut self) -> Result<i64, PlantWireError> {
        Ok(i64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }
    fn f64(&mut self) -> Result<f64, PlantWireError> {
        Ok(f64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }
    fn f64s(&mut self, n: usize) -> Result<Vec<f64>, PlantWireError> {
        // The length is checked against the bytes before anything is allocated.
        let bytes = self.take(
            n.checked_mul(8).ok_or(PlantWireError::Short { what: self.what, len: self.bytes.len() })?,
        )?;
        Ok(bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect())
    }
    fn array<const N: usize>(&mut self) -> Result<[f64; N], PlantWireError> {
        Ok(self.f64s(N)?.try_into().expect("N values"))
    }
    fn end(self) -> Result<(), PlantWireError> {
        match self.bytes.len() - self.at {
            0 => Ok(()),
            extra => Err(PlantWireError::Trailing { what: self.what, extra }),
        }
    }
}

impl PlantSetup {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::new(KIND_SETUP);
        w.0.extend_from_slice(&u16::try_from(self.task.len()).expect("a short task name").to_le_bytes());
        w.0.extend_from_slice(self.task.as_bytes());
        w.u64(self.steps);
        w.f64s(&[self.control_dt]);
        w.len32(self.qpos.len());
        w.len32(self.qvel.len());
        w.f64s(&self.qpos);
        w.f64s(&self.qvel);
        w.f64s(&self.target_pos);
        w.f64s(&self.target_quat);
        w.0
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, PlantWireError> {
        let mut r = Reader::new(bytes, KIND_SETUP, "plant setup")?;
        let n = r.u16()? as usize;
        let task = std::str::from_utf8(r.take(n)?)
            .map_err(|e| PlantWireError::Malformed {
                what: "plant setup",
                reason: format!("task name: {e}"),
            })?
            .to_owned();
        let (steps, control_dt) = (r.u64()?, r.f64()?);
        let (nq, nv) = (r.u32()? as usize, r.u32()? as usize);
        let (qpos, qvel) = (r.f64s(nq)?, r.f64s(nv)?);
        let (target_pos, target_quat) = (r.array::<3>()?, r.array::<4>()?);
        r.end()?;
        Ok(PlantSetup { task, steps, control_dt, qpos, qvel, target_pos, target_quat })
    }
}

impl PlantState {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::new(KIND_STATE);
        w.u64(self.step);
        w.f64s(&[self.t_s]);
        w.len32(self.qpos.len());
        w.len32(self.qvel.len());
        w.f64s(&self.qpos);
        w.f64s(&self.qvel);
        match self.applied {
            Some((plan, index)) => {
                w.i64(i64::try_from(plan).expect("a plan id below 2^63"));
                w.u32(index);
            }
            None => {
                w.i64(-1);
                w.u32(0);
            }
        }
        w.0
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, PlantWireError> {
        let mut r = Reader::new(bytes, KIND_STATE, "plant state")?;
        let (step, t_s) = (r.u64()?, r.f64()?);
        let (nq, nv) = (r.u32()? as usize, r.u32()? as usize);
        let (qpos, qvel) = (r.f64s(nq)?, r.f64s(nv)?);
        let (plan, index) = (r.i64()?, r.u32()?);
        r.end()?;
        let applied = match plan {
            -1 => None,
            p if p >= 0 => Some((p as u64, index)),
            p => {
                return Err(PlantWireError::Malformed { what: "plant state", reason: format!("plan id {p}") })
            }
        };
        Ok(PlantState { step, t_s, qpos, qvel, applied })
    }
}

impl PlantPlan {
    /// Rows of the plan (control steps it covers).
    pub fn steps(&self) -> usize {
        if self.action_dim == 0 {
            0
        } else {
            self.actions.len() / self.action_dim as usize
        }
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut w = Writer::new(KIND_PLAN);
        w.u64(self.id);
        w.u64(self.first_step);
        w.f64s(&[self.first_t_s]);
        w.u32(self.action_dim);
        w.len32(self.steps());
        w.f64s(&self.actions);
        w.0
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, PlantWireError> {
        let mut r = Reader::new(bytes, KIND_PLAN, "plant plan")?;
        let (id, first_step, first_t_s) = (r.u64()?, r.u64()?, r.f64()?);
        let (action_dim, steps) = (r.u32()?, r.u32()? as usize);
        if action_dim == 0 {
            return Err(PlantWireError::Malformed { what: "plant plan", reason: "action length 0".into() });
        }
        let n = steps
            .checked_mul(action_dim as usize)
            .ok_or(PlantWireError::Short { what: "plant plan", len: bytes.len() })?;
        let actions = r.f64s(n)?;
        r.end()?;
        Ok(PlantPlan { id, first_step, first_t_s, action_dim, actions })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_has_the_documented_bytes() {
        let s =
            PlantState { step: 3, t_s: 0.06, qpos: vec![1.5], qvel: vec![-2.0, 0.25], applied: Some((7, 2)) };
        let b = s.encode();
        let mut want = b"PGPL".to_vec();
        want.extend_from_slice(&[1, 0, 2, 0]); // version 1, kind 2 (state)
        want.extend_from_slice(&3u64.to_le_bytes());
        want.extend_from_slice(&0.06f64.to_le_bytes());
        want.extend_from_slice(&[1, 0, 0, 0, 2, 0, 0, 0]); // nq 1, nv 2
        for v in [1.5f64, -2.0, 0.25] {
            want.extend_from_slice(&v.to_le_bytes());
        }
        want.extend_from_slice(&7i64.to_le_bytes());
        want.extend_from_slice(&2u32.to_le_bytes());
        assert_eq!(b, want);
        assert_eq!(b.len(), 8 + 8 + 8 + 8 + 3 * 8 + 8 + 4);
        assert_eq!(PlantState::decode(&b).unwrap(), s);
        let hold = PlantState { applied: None, ..s };
        let b = hold.encode();
        assert_eq!(&b[b.len() - 12..b.len() - 4], &(-1i64).to_le_bytes());
        assert_eq!(PlantState::decode(&b).unwrap(), hold);
    }

    #[test]
    fn a_plan_and_a_setup_round_trip() {
        let p = PlantPlan {
            id: 4,
            first_step: 9,
            first_t_s: 0.18,
            action_dim: 2,
            actions: vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
        };
        assert_eq!(p.steps(), 3);
        let b = p.encode();
        assert_eq!(b.len(), 8 + 8 + 8 + 8 + 4 + 4 + 6 * 8);
        assert_eq!(
            u32::from_le_bytes(b[36..40].try_into().unwrap()),
            3,
            "the row count after the action length"
        );
        assert_eq!(PlantPlan::decode(&b).unwrap(), p);
        let s = PlantSetup {
            task: "push".into(),
            steps: 500,
            control_dt: 0.02,
            qpos: vec![0.1; 16],
            qvel: vec![0.0; 15],
            target_pos: [0.6, 0.0, 0.05],
            target_quat: [1.0, 0.0, 0.0, 0.0],
        };
        let b = s.encode();
        assert_eq!(&b[8..14], &[4, 0, b'p', b'u', b's', b'h']);
        assert_eq!(PlantSetup::decode(&b).unwrap(), s);
    }

    #[test]
    fn bad_bytes_are_refused_naming_what_is_wrong() {
        let b =
            PlantState { step: 1, t_s: 0.0, qpos: vec![0.0; 2], qvel: vec![0.0; 2], applied: None }.encode();
        assert_eq!(PlantState::decode(b"JUNKJUNK"), Err(PlantWireError::Magic));
        let mut v2 = b.clone();
        v2[4] = 2;
        assert_eq!(PlantState::decode(&v2), Err(PlantWireError::Version { found: 2 }));
        assert_eq!(
            PlantPlan::decode(&b),
            Err(PlantWireError::Kind { found: 2, expected: 3, what: "plant plan" })
        );
        assert!(matches!(PlantState::decode(&b[..b.len() - 1]), Err(PlantWireError::Short { .. })));
        let mut long = b.clone();
        long.push(0);
        assert_eq!(
            PlantState::decode(&long),
            Err(PlantWireError::Trailing { what: "plant state", extra: 1 })
        );
        // A length field far beyond the message is an error, not an allocation.
        let mut huge = b;
        huge[24..28].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(PlantState::decode(&huge), Err(PlantWireError::Short { .. })));
        let e = PlantWireError::Version { found: 2 }.to_string();
        assert_eq!(e, "plant message version 2, this build speaks version 1");
    }
}
