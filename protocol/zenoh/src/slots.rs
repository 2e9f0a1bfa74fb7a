//! What the liveliness tokens and `bye` messages of a run said: the presence of
//! each process slot (worker slots for the planner, the planner for a worker).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use pgcem_protocol::transport::Presence;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Seen {
    pid: u32,
    alive: bool,
    said_bye: bool,
    /// When the token went (while it is gone).
    lost_at: Option<Instant>,
    /// When the token (last) appeared.
    joined_at: Option<Instant>,
}

/// Presence per slot, fed from Zenoh callbacks (hence shared and locked).
#[derive(Clone, Default)]
pub(crate) struct Slots(Arc<Mutex<HashMap<usize, Seen>>>);

impl Slots {
    fn with<R>(&self, f: impl FnOnce(&mut HashMap<usize, Seen>) -> R) -> R {
        // A callback that panicked cannot leave the map half-written: entries are Copy.
        let mut map = self.0.lock().unwrap_or_else(|p| p.into_inner());
        f(&mut map)
    }

    /// A token of `pid` in `slot` appeared (a restarted process replaces the old one).
    pub(crate) fn token_put(&self, slot: usize, pid: u32) {
        let joined_at = Some(Instant::now());
        self.with(|m| m.insert(slot, Seen { pid, alive: true, said_bye: false, lost_at: None, joined_at }));
    }

    /// The token of `pid` in `slot` disappeared.
    pub(crate) fn token_deleted(&self, slot: usize, pid: u32) {
        self.with(|m| {
            if let Some(seen) = m.get_mut(&slot).filter(|s| s.pid == pid) {
                seen.alive = false;
                seen.lost_at = Some(Instant::now());
            }
        })
    }

    /// `pid` in `slot` announced a clean exit.
    pub(crate) fn bye(&self, slot: usize, pid: u32) {
        self.with(|m| {
            m.entry(slot)
                .or_insert(Seen { pid, alive: false, said_bye: true, lost_at: None, joined_at: None })
                .said_bye = true;
        })
    }

    /// When the token of a process that did not say bye went (`None` while it is
    /// there, after a bye, or if it was never seen).
    pub(crate) fn lost_without_bye(&self, slot: usize) -> Option<Instant> {
        self.with(|m| m.get(&slot).filter(|s| !s.alive && !s.said_bye).and_then(|s| s.lost_at))
    }

    /// Whether the token of `slot` appeared after `t`.
    pub(crate) fn joined_after(&self, slot: usize, t: Instant) -> bool {
        self.with(|m| m.get(&slot).and_then(|s| s.joined_at).is_some_and(|at| at > t))
    }

    /// Alive while the token is there; after that Absent if the process said bye
    /// (an exit), Dead if not (a crash, a kill, a lost host); Absent if never seen.
    pub(crate) fn presence(&self, slot: usize) -> Presence {
        self.with(|m| match m.get(&slot) {
            None => Presence::Absent,
            Some(s) if s.alive => Presence::Alive { pid: s.pid },
            Some(s) if s.said_bye => Presence::Absent,
            Some(s) => Presence::Dead { pid: s.pid },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_that_goes_without_bye_is_a_death() {
        let slots = Slots::default();
        assert_eq!(slots.presence(3), Presence::Absent);
        slots.token_put(3, 41);
        assert_eq!(slots.presence(3), Presence::Alive { pid: 41 });
        slots.token_deleted(3, 41);
        assert_eq!(slots.presence(3), Presence::Dead { pid: 41 });
        // restarted in the same slot
        slots.token_put(3, 42);
        assert_eq!(slots.presence(3), Presence::Alive { pid: 42 });
        // the old process's late delete does not touch the new one
        slots.token_deleted(3, 41);
        assert_eq!(slots.presence(3), Presence::Alive { pid: 42 });
    }

    #[test]
    fn a_token_that_goes_after_bye_is_an_exit() {
        let slots = Slots::default();
        slots.token_put(0, 7);
        slots.bye(0, 7);
        assert_eq!(slots.presence(0), Presence::Alive { pid: 7 }, "still there until the token goes");
        slots.token_deleted(0, 7);
        assert_eq!(slots.presence(0), Presence::Absent);
    }
}
