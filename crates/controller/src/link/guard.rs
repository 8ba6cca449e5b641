//! The command guard: the last code before a joint command leaves for any robot link.
//!
//! [`Guarded`] wraps a [`RobotLink`]: every state it polls is remembered (with its arrival time on
//! this host's clock), and every command it sends must be finite, within the joint limits, a step
//! from the previous command no larger than the speed limit allows for the time since it, and
//! based on a fresh robot state that it does not run away from. A command that fails is never
//! sent; the caller faults and the robot holds the last command that passed (on a UR the servo
//! program's watchdog and stop word hold it).
//!
//! # Real-time
//! [`Guarded::send`] and [`Guarded::poll`] add a few comparisons per joint: no allocation, no
//! locks.

use super::{LinkError, LinkStats, RobotLink};
use nalgebra::SVector;
use truepose_bus::now_ns;

/// Why the guard refused a command (joints 1-based, angles in degrees).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GuardError {
    /// A joint value is NaN or infinite.
    #[error("command guard: joint {joint} is not finite")]
    NonFinite {
        /// 1-based joint.
        joint: u8,
    },
    /// A joint lies outside its limits.
    #[error("command guard: joint {joint} at {value_deg:.3}° is outside its limits")]
    OutOfLimits {
        /// 1-based joint.
        joint: u8,
        /// The commanded value (deg).
        value_deg: f64,
    },
    /// A joint would move faster than the speed limit since the previous command.
    #[error("command guard: joint {joint} would step {step_deg:.4}° where {allowed_deg:.4}° is allowed")]
    StepTooLarge {
        /// 1-based joint.
        joint: u8,
        /// The step (deg).
        step_deg: f64,
        /// The largest step allowed for the time since the previous command (deg).
        allowed_deg: f64,
    },
    /// No robot state arrived recently enough to base a command on.
    #[error("command guard: the newest robot state is {age_ms:.1} ms old")]
    NoFreshState {
        /// Age of the newest state (ms; infinite when none ever arrived).
        age_ms: f64,
    },
    /// The command would lead the robot's measured joints by more than the servo can lag.
    #[error("command guard: joint {joint} would lead the robot by {lead_deg:.3}°")]
    TooFarFromRobot {
        /// 1-based joint.
        joint: u8,
        /// The lead (deg).
        lead_deg: f64,
    },
}

/// The limits a command must respect.
#[derive(Debug, Clone, Copy)]
pub struct CommandGuard {
    /// Joint limits (rad).
    pub limits_rad: [(f64, f64); 6],
    /// Largest joint speed (rad/s).
    pub max_speed_rad_s: f64,
    /// The loop's period (ns): a step is allowed at least one period's worth of motion.
    pub period_ns: u64,
    /// The newest robot state may be at most this old (ns).
    pub max_state_age_ns: u64,
    /// A command may lead the measured joints by at most this (rad).
    pub max_lead_rad: f64,
}

impl CommandGuard {
    /// Slack on the speed limit: the controller's own step limit is exactly the speed over the
    /// rate, and a cycle may come early by jitter.
    pub const SPEED_SLACK: f64 = 1.5;

    /// Checks `q` sent at `now_ns`, after `last` (the previous command and when it was sent),
    /// against `state` (the newest robot joints and when they arrived).
    pub fn check(
        &self,
        q: &SVector<f64, 6>,
        now_ns: u64,
        last: Option<(u64, SVector<f64, 6>)>,
        state: Option<(u64, SVector<f64, 6>)>,
    ) -> Result<(), GuardError> {
        for j in 0..6 {
            let joint = j as u8 + 1;
            if !q[j].is_finite() {
                return Err(GuardError::NonFinite { joint });
            }
            let (lo, hi) = self.limits_rad[j];
            if !(q[j] >= lo && q[j] <= hi) {
                return Err(GuardError::OutOfLimits { joint, value_deg: q[j].to_degrees() });
            }
        }
        let Some((arrived, q_state)) = state else {
            return Err(GuardError::NoFreshState { age_ms: f64::INFINITY });
        };
        let age = now_ns.saturating_sub(arrived);
        if age > self.max_state_age_ns {
            return Err(GuardError::NoFreshState { age_ms: age as f64 / 1e6 });
        }
        let (since, from) = match last {
            Some((t, q_last)) => (now_ns.saturating_sub(t), q_last),
            // The first command starts from the robot's own joints.
            None => (0, q_state),
        };
        // At least one period's motion, at most two: a stall does not widen what the next step
        // may do (the controller steps by one period's motion whatever the time).
        let since = since.clamp(self.period_ns, 2 * self.period_ns);
        let allowed = self.max_speed_rad_s * (since as f64 * 1e-9) * Self::SPEED_SLACK;
        for j in 0..6 {
            let joint = j as u8 + 1;
            let step = (q[j] - from[j]).abs();
            if !(step <= allowed) {
                return Err(GuardError::StepTooLarge {
                    joint,
                    step_deg: step.to_degrees(),
                    allowed_deg: allowed.to_degrees(),
                });
            }
            let lead = (q[j] - q_state[j]).abs();
            if !(lead <= self.max_lead_rad) {
                return Err(GuardError::TooFarFromRobot { joint, lead_deg: lead.to_degrees() });
            }
        }
        Ok(())
    }
}

/// A robot link behind the command guard.
pub struct Guarded<'a> {
    link: &'a mut dyn RobotLink,
    guard: CommandGuard,
    last: Option<(u64, SVector<f64, 6>)>,
    state: Option<(u64, SVector<f64, 6>)>,
}

impl std::fmt::Debug for Guarded<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Guarded").field("guard", &self.guard).finish()
    }
}

impl<'a> Guarded<'a> {
    /// `link` behind `guard`.
    pub fn new(link: &'a mut dyn RobotLink, guard: CommandGuard) -> Self {
        Self { link, guard, last: None, state: None }
    }

    /// The last command that passed the guard.
    pub fn last_sent(&self) -> Option<SVector<f64, 6>> {
        self.last.map(|(_, q)| q)
    }

    /// Holds the robot at the last command that passed, or, when none did, at its last
    /// validated state (nothing when there is none): never at an unchecked position.
    pub fn hold(&mut self) -> Result<(), LinkError> {
        match self.last.or(self.state) {
            Some((_, q)) => self.link.stop(&q),
            None => Ok(()),
        }
    }
}

impl RobotLink for Guarded<'_> {
    fn poll(&mut self, f: &mut dyn FnMut(u64, SVector<f64, 6>, SVector<f64, 6>)) -> Result<(), LinkError> {
        let (state, limits) = (&mut self.state, &self.guard.limits_rad);
        self.link.poll(&mut |t, q, qd| {
            // Only a state that passes the joint-state validator is a basis for a command (the
            // controller runs the same validator and counts the others).
            if truepose_bus::validate::joint_state(&q.into(), &qd.into(), limits).is_ok() {
                // Fresh by the state's own stamp (arrival on RTDE, publish time on the bus; the
                // same host clock), never later than now: a backlog is as old as it is.
                *state = Some((t.min(now_ns()), q));
            }
            f(t, q, qd)
        })
    }

    /// Sends `q` if it passes the guard; a refused command is not sent
    /// ([`LinkError::Refused`]).
    fn send(&mut self, q: &SVector<f64, 6>) -> Result<(), LinkError> {
        let now = now_ns();
        self.guard.check(q, now, self.last, self.state).map_err(LinkError::Refused)?;
        self.last = Some((now, *q));
        self.link.send(q)
    }

    fn stop(&mut self, _q: &SVector<f64, 6>) -> Result<(), LinkError> {
        self.hold()
    }

    fn keep_alive(&mut self) -> Result<(), LinkError> {
        self.link.keep_alive()
    }

    fn paces(&self) -> bool {
        self.link.paces()
    }

    fn warm(&mut self) {
        self.link.warm();
    }

    fn wait_state(&mut self, timeout_ns: u64) {
        self.link.wait_state(timeout_ns);
    }

    fn stats(&self) -> LinkStats {
        self.link.stats()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A link that records what it was asked to send.
    #[derive(Debug, Default)]
    struct Recorder {
        states: Vec<SVector<f64, 6>>,
        sent: Vec<SVector<f64, 6>>,
        stopped: Vec<SVector<f64, 6>>,
    }

    impl RobotLink for Recorder {
        fn poll(&mut self, f: &mut dyn FnMut(u64, SVector<f64, 6>, SVector<f64, 6>)) -> Result<(), LinkError> {
            for q in self.states.drain(..) {
                f(now_ns(), q, SVector::zeros());
            }
            Ok(())
        }
        fn send(&mut self, q: &SVector<f64, 6>) -> Result<(), LinkError> {
            self.sent.push(*q);
            Ok(())
        }
        fn stop(&mut self, q: &SVector<f64, 6>) -> Result<(), LinkError> {
            self.stopped.push(*q);
            Ok(())
        }
    }

    pub(crate) fn guard() -> CommandGuard {
        CommandGuard {
            limits_rad: [(-6.0, 6.0); 6],
            max_speed_rad_s: 2.0,
            period_ns: 2_000_000,
            max_state_age_ns: 100_000_000,
            max_lead_rad: 0.2,
        }
    }

    #[test]
    fn the_guard_refuses_each_bad_command_and_sends_none_of_them() {
        let mut rec = Recorder { states: vec![SVector::repeat(0.1)], ..Default::default() };
        {
            let mut g = Guarded::new(&mut rec, guard());
            // Before any state: nothing to base a command on.
            assert!(matches!(g.send(&SVector::repeat(0.1)), Err(LinkError::Refused(GuardError::NoFreshState { .. }))));
            g.poll(&mut |_, _, _| {}).unwrap();
            assert!(g.send(&SVector::repeat(0.1)).is_ok());
            let mut nan = SVector::repeat(0.1);
            nan[3] = f64::NAN;
            assert_eq!(g.send(&nan), Err(LinkError::Refused(GuardError::NonFinite { joint: 4 })));
            let mut inf = SVector::repeat(0.1);
            inf[0] = f64::NEG_INFINITY;
            assert_eq!(g.send(&inf), Err(LinkError::Refused(GuardError::NonFinite { joint: 1 })));
            let mut far = SVector::repeat(0.1);
            far[2] = 6.5;
            assert!(matches!(g.send(&far), Err(LinkError::Refused(GuardError::OutOfLimits { joint: 3, .. }))));
            let mut jump = SVector::repeat(0.1);
            jump[1] += 0.05; // 2 rad/s × 2 ms × 1.5 = 6 mrad allowed
            assert!(matches!(g.send(&jump), Err(LinkError::Refused(GuardError::StepTooLarge { joint: 2, .. }))));
            let mut small = SVector::repeat(0.1);
            small[1] += 0.004;
            assert!(g.send(&small).is_ok());
            g.hold().unwrap();
        }
        assert_eq!(rec.sent.len(), 2, "only the two good commands left: {:?}", rec.sent);
        assert!(rec.sent.iter().all(|q| q.iter().all(|v| v.is_finite())));
        assert_eq!(rec.stopped.len(), 1);
        assert!((rec.stopped[0][1] - 0.104).abs() < 1e-12, "held at the last good command");
    }

    #[test]
    fn a_stale_state_or_a_runaway_command_is_refused() {
        let g = guard();
        let q = SVector::repeat(0.1);
        let now = 1_000_000_000_000;
        assert!(matches!(g.check(&q, now, None, Some((now - 200_000_000, q))), Err(GuardError::NoFreshState { .. })));
        // The robot lags 0.25 rad behind the previous command: the next step is small, but the
        // command runs away from the robot.
        let lagging = q - SVector::repeat(0.25);
        assert!(matches!(
            g.check(&q, now, Some((now - 2_000_000, q)), Some((now, lagging))),
            Err(GuardError::TooFarFromRobot { joint: 1, .. })
        ));
        assert_eq!(g.check(&q, now, Some((now - 2_000_000, q)), Some((now, q))), Ok(()));
    }
}
