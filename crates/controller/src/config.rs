//! The controller's settings: one place for every default and derived rule. Internal units
//! (ns, rad, mm) are in the field names; the command line and `config/controller.toml` take the
//! user's units and convert once (`truepose run`).

use serde::Serialize;

/// How targets are corrected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Mode {
    /// Correction rounds per target: converge, settle, proceed (insertion).
    Static,
    /// The targets are waypoints of a path: the first is approached as a static target, then the
    /// path is followed at constant speed (linear in position, slerp in orientation) while every
    /// tracker sample updates the correction through a first-order filter; the last waypoint is
    /// again a static target.
    Path,
}

/// Controller settings. Units in the names.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Config {
    /// Mode.
    pub mode: Mode,
    /// Use tracker feedback (false: calibrated model only).
    pub feedback: bool,
    /// Correction rounds per target, at most.
    pub max_rounds: u32,
    /// Tracker samples averaged per round.
    pub samples_per_round: u32,
    /// Settled: every joint within this of its goal (rad) …
    pub settle_rad: f64,
    /// … and slower than this (rad/s).
    pub settle_velocity_rad_s: f64,
    /// Converged: tool position error below this (mm) …
    pub converge_mm: f64,
    /// … and orientation error below this (deg).
    pub converge_deg: f64,
    /// Correction gain per round (1 = full step).
    pub gain: f64,
    /// Largest correction, translation (mm).
    pub clamp_mm: f64,
    /// Largest correction, rotation (deg).
    pub clamp_deg: f64,
    /// Samples older than this (exposure to use) are not used (ns).
    pub max_sample_age_ns: u64,
    /// No fresh sample for this long: tracker stale, correction frozen (ns).
    /// A sample further than this from the round's running mean is rejected (mm).
    pub outlier_mm: f64,
    /// Largest joint speed commanded (rad/s).
    pub max_joint_speed_rad_s: f64,
    /// Largest joint step per cycle (rad): [`Config::for_rate`] derives it from
    /// `max_joint_speed_rad_s` and the loop rate.
    pub max_step_rad: f64,
    /// The robot must settle within this after a new goal (ns), else the program faults.
    pub settle_timeout_ns: u64,
    /// Path mode: speed along the path, translation (mm/s) …
    pub path_speed_mm_s: f64,
    /// … and rotation (deg/s); a segment takes the longer of the two.
    pub path_speed_deg_s: f64,
    /// Path mode: time constant of the correction filter (ns).
    pub path_tau_ns: u64,
    /// No joint state for this long: the robot link is dead, the program stops (ns; used by the runner).
    pub robot_timeout_ns: u64,
    /// With feedback, a tracker that is lost (dead or stale) faults the program (the robot
    /// holds); `false` ("feedback optional"): the correction freezes and the program goes on.
    pub feedback_required: bool,
    /// With feedback, the robot does not move before a valid tracker sample arrived; none within
    /// this long faults before the start (ns).
    pub tracker_wait_ns: u64,
    /// A static target (or the path) that gets no accepted sample for this long faults (ns).
    pub measure_timeout_ns: u64,
    /// The command guard: a command may lead the robot's measured joints by at most this (rad).
    pub max_lead_rad: f64,
    /// Static targets are approached consistently: every goal is reached by the same final move,
    /// from a via point this far off it on every joint (rad; 0: straight to the goal; at most
    /// 0.5°), each joint's side fixed by the target (the pattern that moves the tool least), so a
    /// joint's lost motion is taken up the same way at every target and every round.
    pub approach_rad: f64,
    /// Estimate the tracker clock's offset from the robot's online, from the motion
    /// (`false`: the clocks are taken to agree).
    pub estimate_clock: bool,
    /// The largest tracker clock offset believed (ns).
    pub max_clock_offset_ns: u64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            mode: Mode::Static,
            feedback: true,
            max_rounds: 5,
            samples_per_round: 100,
            settle_rad: 5e-6,
            settle_velocity_rad_s: 2e-3,
            converge_mm: 0.03,
            converge_deg: 0.01,
            gain: 1.0,
            clamp_mm: 2.0,
            clamp_deg: 0.5,
            max_sample_age_ns: 100_000_000,
            outlier_mm: 1.0,
            max_joint_speed_rad_s: 115f64.to_radians(),
            max_step_rad: 115f64.to_radians() / DEFAULT_RATE_HZ,
            settle_timeout_ns: 5_000_000_000,
            path_speed_mm_s: 20.0,
            path_speed_deg_s: 5.0,
            path_tau_ns: 200_000_000,
            robot_timeout_ns: 100_000_000,
            feedback_required: true,
            tracker_wait_ns: 3_000_000_000,
            measure_timeout_ns: 2_000_000_000,
            max_lead_rad: 30f64.to_radians(),
            approach_rad: 0.02f64.to_radians(),
            estimate_clock: true,
            max_clock_offset_ns: 50_000_000,
        }
    }
}

/// Room for a streamed program (targets), allocated before the loop starts.
pub const DEFAULT_PROGRAM_CAPACITY: usize = 100_000;

/// The loop rate when the robot does not set one (Hz): an e-Series UR's.
pub const DEFAULT_RATE_HZ: f64 = 500.0;

/// A setting outside the range that keeps it a limit. `key` is the user's name of the setting,
/// in the user's units (`truepose run`'s flag and `config/controller.toml` key, without `--`).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{key} {}: {allowed}", shown(*.value))]
pub struct ConfigError {
    /// The setting (`max_joint_speed_deg_s`, `rounds`, …).
    pub key: &'static str,
    /// Its value, in the key's units.
    pub value: f64,
    /// What is allowed, in words.
    pub allowed: &'static str,
}

/// A value as a user wrote it: at most six decimals, no trailing zeros (a unit conversion's last
/// bit is not shown: 10⁹ °/s, not 1000000000.0000001); a huge or tiny one in exponent form
/// (`1e308`, not 309 digits; `1e-300`, not 0).
pub fn shown(v: f64) -> String {
    let a = v.abs();
    if a.is_finite() && (a >= 1e9 || (a > 0.0 && a < 1e-4)) {
        return format!("{v:e}");
    }
    let t = format!("{v:.6}");
    let t = if t.contains('.') { t.trim_end_matches('0').trim_end_matches('.') } else { &t };
    t.to_owned()
}

/// The ranges of [`Config::validate`]: `(key, lowest, lowest allowed itself, highest, words)`, in
/// the keys' units. Each keeps its setting a limit: a value past the top switches the check off
/// (a 10⁹ °/s speed limit, a robot timeout of hours), one at or below the bottom stops everything.
pub const RANGES: [(&str, f64, bool, f64, &str); 16] = [
    ("max_joint_speed_deg_s", 0.0, false, 180.0, "0 < speed ≤ 180 deg/s (a UR's fastest joint)"),
    ("clamp_mm", 0.0, true, 10.0, "0 … 10 mm (a larger correction is a calibration gone wrong)"),
    ("clamp_deg", 0.0, true, 2.0, "0 … 2°"),
    ("max_sample_age_ms", 0.0, false, 500.0, "0 < age ≤ 500 ms"),
    ("robot_timeout_ms", 0.0, false, 1000.0, "0 < timeout ≤ 1000 ms"),
    ("tracker_wait_ms", 0.0, false, 60_000.0, "0 < wait ≤ 60 000 ms"),
    ("measure_timeout_ms", 0.0, false, 60_000.0, "0 < timeout ≤ 60 000 ms"),
    ("path_speed_mm_s", 0.0, false, 1000.0, "0 < speed ≤ 1000 mm/s (a UR's tool speed limit)"),
    ("path_speed_deg_s", 0.0, false, 180.0, "0 < speed ≤ 180 deg/s"),
    ("path_tau_ms", 0.0, false, 10_000.0, "0 < time constant ≤ 10 000 ms"),
    ("rounds", 1.0, true, 100.0, "1 … 100 rounds"),
    ("samples", 1.0, true, 10_000.0, "1 … 10 000 samples"),
    ("approach_deg", 0.0, true, 0.5, "0 … 0.5°"),
    ("max_clock_offset_ms", 0.0, true, 1000.0, "0 … 1000 ms"),
    ("converge_mm", 0.0, false, 10.0, "0 < tolerance ≤ 10 mm"),
    ("converge_deg", 0.0, false, 2.0, "0 < tolerance ≤ 2°"),
];

impl Config {
    /// Every setting within [`RANGES`] (NaN is outside every range), the gain in (0, 1] and the
    /// outlier gate positive. The first one outside is the error.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let ms = |ns: u64| ns as f64 / 1e6;
        let values = [
            self.max_joint_speed_rad_s.to_degrees(),
            self.clamp_mm,
            self.clamp_deg,
            ms(self.max_sample_age_ns),
            ms(self.robot_timeout_ns),
            ms(self.tracker_wait_ns),
            ms(self.measure_timeout_ns),
            self.path_speed_mm_s,
            self.path_speed_deg_s,
            ms(self.path_tau_ns),
            f64::from(self.max_rounds),
            f64::from(self.samples_per_round),
            self.approach_rad.to_degrees(),
            ms(self.max_clock_offset_ns),
            self.converge_mm,
            self.converge_deg,
        ];
        for ((key, lo, lo_in, hi, allowed), value) in RANGES.into_iter().zip(values) {
            let above = if lo_in { value >= lo } else { value > lo };
            if !(above && value <= hi) {
                return Err(ConfigError { key, value, allowed });
            }
        }
        for (key, value, hi, allowed) in [
            ("gain", self.gain, 1.0, "0 < gain ≤ 1"),
            ("outlier_mm", self.outlier_mm, 100.0, "0 < gate ≤ 100 mm"),
            ("max_lead_deg", self.max_lead_rad.to_degrees(), 90.0, "0 < lead ≤ 90°"),
        ] {
            if !(value > 0.0 && value <= hi) {
                return Err(ConfigError { key, value, allowed });
            }
        }
        Ok(())
    }
}

impl Config {
    /// The same settings for a loop at `rate_hz`: the joint step per cycle follows from the speed
    /// limit.
    pub fn for_rate(self, rate_hz: f64) -> Self {
        Self { max_step_rad: self.max_joint_speed_rad_s / rate_hz, ..self }
    }

    /// No valid sample for this long: the tracker is stale and the correction frozen (ns).
    /// The rule: three times the largest sample age.
    pub fn tracker_timeout_ns(&self) -> u64 {
        self.max_sample_age_ns.saturating_mul(3)
    }
}

impl Config {
    /// The command guard for a loop at `rate_hz` on a robot with `limits_rad`: the speed limit,
    /// just over the robot timeout as the largest state age, the largest lead.
    pub fn guard(&self, limits_rad: [(f64, f64); 6], rate_hz: f64) -> crate::link::CommandGuard {
        crate::link::CommandGuard {
            limits_rad,
            max_speed_rad_s: self.max_joint_speed_rad_s,
            period_ns: (1e9 / rate_hz) as u64,
            // A backstop behind the runner's robot timeout (which reports a lost robot as such):
            // the timeout, two cycles and 10 ms of transport.
            max_state_age_ns: self.robot_timeout_ns + 2 * (1e9 / rate_hz) as u64 + 10_000_000,
            max_lead_rad: self.max_lead_rad,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_a_switched_off_limit_is_refused_by_name() {
        assert_eq!(Config::default().validate(), Ok(()));
        let refused = |c: Config| c.validate().map_err(|e| e.key);
        let d = Config::default();
        assert_eq!(refused(Config { max_joint_speed_rad_s: 1e9, ..d }), Err("max_joint_speed_deg_s"));
        assert_eq!(refused(Config { max_joint_speed_rad_s: f64::NAN, ..d }), Err("max_joint_speed_deg_s"));
        assert_eq!(refused(Config { clamp_mm: 1e9, ..d }), Err("clamp_mm"));
        assert_eq!(refused(Config { robot_timeout_ns: 1_000_000_000_000_000, ..d }), Err("robot_timeout_ms"));
        assert_eq!(refused(Config { max_sample_age_ns: 1_000_000_000_000_000, ..d }), Err("max_sample_age_ms"));
        assert_eq!(refused(Config { tracker_wait_ns: u64::MAX, ..d }), Err("tracker_wait_ms"));
        assert_eq!(refused(Config { path_speed_mm_s: 1e9, ..d }), Err("path_speed_mm_s"));
        assert_eq!(refused(Config { max_rounds: 1_000_000, ..d }), Err("rounds"));
        assert_eq!(refused(Config { samples_per_round: 0, ..d }), Err("samples"));
        assert_eq!(refused(Config { gain: 0.0, ..d }), Err("gain"));
        // The edges themselves are limits.
        assert_eq!(refused(Config { clamp_mm: 0.0, max_rounds: 100, ..d }), Ok(()));
        assert_eq!(refused(Config { max_joint_speed_rad_s: 180f64.to_radians(), ..d }), Ok(()));
        assert_eq!([shown(1e308), shown(1e-300), shown(2.5), shown(f64::NAN)], ["1e308", "1e-300", "2.5", "NaN"]);
    }
}
