//! The tracker's own clock: it stamps exposures in its time, which is off the robot's by an offset
//! that drifts (a free-running crystal: ±20 ppm for a plain XO, a median 78 ppm among NTP hosts —
//! reference/realism.md §4). The controller has to estimate the offset from the data.

/// A tracker clock: `tracker_time = robot_time + offset + drift · (robot_time − start)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerClock {
    /// Offset at the start (ms); positive: the tracker's clock is ahead.
    pub offset_ms: f64,
    /// Drift (ppm); positive: the tracker's clock runs fast.
    pub drift_ppm: f64,
}

impl TrackerClock {
    /// A clock in step with the robot's.
    pub const EXACT: TrackerClock = TrackerClock { offset_ms: 0.0, drift_ppm: 0.0 };

    /// The offset at `robot_ns`, `start_ns` being the robot time the drift counts from (ns).
    pub fn offset_ns(&self, robot_ns: u64, start_ns: u64) -> f64 {
        self.offset_ms * 1e6 + self.drift_ppm * 1e-6 * robot_ns.saturating_sub(start_ns) as f64
    }

    /// The tracker's stamp of an event at `robot_ns` (ns; never below 1).
    pub fn stamp(&self, robot_ns: u64, start_ns: u64) -> u64 {
        let t = robot_ns as f64 + self.offset_ns(robot_ns, start_ns);
        if t >= 1.0 { t.round() as u64 } else { 1 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offset_and_drift() {
        let c = TrackerClock { offset_ms: 2.0, drift_ppm: 50.0 };
        let start = 1_000_000_000_000;
        assert_eq!(c.stamp(start, start), start + 2_000_000);
        // 60 s later: 2 ms + 50 ppm · 60 s = 5 ms ahead.
        assert_eq!(c.stamp(start + 60_000_000_000, start), start + 60_000_000_000 + 5_000_000);
        assert_eq!(TrackerClock::EXACT.stamp(start + 7, start), start + 7);
        assert_eq!(TrackerClock { offset_ms: -5.0, drift_ppm: 0.0 }.stamp(10, 0), 1);
    }
}
