//! Telling a peer's death from a pause: Zenoh withdraws a peer's liveliness token
//! when its session lease runs out, which also happens when the peer lives but
//! the other side was silent (SIGSTOP, a debugger, a laptop lid). A token that
//! went in such a silence is [`Presence::Rejoining`](pgcem_protocol::transport::Presence::Rejoining)
//! for [`REJOIN`]: the links come back (workers reconnect to the planner's listen
//! endpoint) and the run goes on, as it does over iceoryx2.

use std::time::{Duration, Instant};

/// A gap longer than this, in a process that calls its transport every few
/// hundred milliseconds, is a pause.
pub(crate) const PAUSE: Duration = Duration::from_secs(2);

/// How long after a pause a peer lost in it may take to come back before it counts as dead.
pub const REJOIN: Duration = Duration::from_secs(30);

/// The planner's own pauses: gaps between its calls into the transport (beyond
/// the time a call was asked to block).
#[derive(Debug)]
pub(crate) struct OwnPauses {
    last: Instant,
    /// The latest pause: from, to.
    latest: Option<(Instant, Instant)>,
}

impl OwnPauses {
    pub(crate) fn new(now: Instant) -> Self {
        Self { last: now, latest: None }
    }

    /// A call into the transport at `now`; the previous one may have blocked until `idle_until`.
    pub(crate) fn touch(&mut self, now: Instant, idle_until: Option<Instant>) {
        let quiet_from = idle_until.map_or(self.last, |u| u.max(self.last));
        if now.saturating_duration_since(quiet_from) > PAUSE {
            self.latest = Some((quiet_from, now));
        }
        self.last = now;
    }

    /// Whether a peer whose token went at `lost_at` lost it in our latest pause
    /// (or just after: the closed links are read when we resume) and may still come back.
    pub(crate) fn excuses(&self, lost_at: Instant, now: Instant) -> bool {
        self.latest.is_some_and(|(from, to)| lost_at >= from && lost_at <= to + PAUSE && now < to + REJOIN)
    }
}

/// A worker's view of the planner: a token that went after the planner had sent
/// nothing for [`PAUSE`] is the lease of a silent (paused) planner, not a crash
/// (a killed process's links close at once, in the middle of its plans).
pub(crate) fn lost_in_peer_silence(lost_at: Instant, last_heard: Instant, now: Instant) -> bool {
    lost_at.saturating_duration_since(last_heard) >= PAUSE && now.saturating_duration_since(lost_at) < REJOIN
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_loss_in_the_planners_own_pause_is_excused_for_the_rejoin_window() {
        let t0 = Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let mut p = OwnPauses::new(t0);
        // Calls every 0.25 s, one of them asked to block for 5 s: no pause.
        p.touch(at(0.25), None);
        p.touch(at(5.5), Some(at(5.25)));
        assert!(!p.excuses(at(5.4), at(5.6)), "a loss while the planner was active is a death");
        // Stopped from 5.5 to 16.5 s.
        p.touch(at(16.5), None);
        assert!(p.excuses(at(15.5), at(17.0)), "lost by the lease during the pause");
        assert!(p.excuses(at(17.0), at(17.5)), "or read just after it");
        assert!(!p.excuses(at(19.0), at(19.5)), "a loss well after the pause is a death");
        assert!(!p.excuses(at(15.5), at(16.5) + REJOIN), "the window closes");
        assert!(!p.excuses(at(5.0), at(17.0)), "lost before the pause began");
    }

    #[test]
    fn a_planner_token_lost_right_after_a_plan_is_a_death() {
        let t0 = Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        assert!(!lost_in_peer_silence(at(0.1), at(0.0), at(0.2)), "killed while planning");
        assert!(lost_in_peer_silence(at(10.0), at(0.0), at(10.5)), "lease after 10 s of silence");
        assert!(!lost_in_peer_silence(at(10.0), at(0.0), at(10.0) + REJOIN), "window over");
    }
}
