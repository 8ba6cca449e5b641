//! One validator per payload type, used wherever that payload enters a process: the controller
//! (tracker samples, joint states, streamed targets), `tracker-bridge` (the samples it makes from
//! NatNet frames) and `collect`. Each returns a typed, `Copy` reason; the caller counts it.
//!
//! Every comparison is NaN-safe (`!(x <= limit)`): a NaN fails every gate.
//!
//! # Real-time
//! Pure functions on `Copy` data: no allocation, no locks, bounded work.

use crate::{Target, TrackerSample};

/// A unit quaternion's norm may differ from 1 by this much (what a float32 wire format keeps).
pub const QUATERNION_NORM_TOL: f64 = 1e-3;
/// An exposure may lie this far in the future of the receiver's clock (ns): clock skew between
/// the stamping and the receiving process of one host.
pub const CLOCK_SKEW_NS: u64 = 1_000_000;
/// No position in a cell is farther than this from the tracker (mm).
pub const MAX_POSITION_MM: f64 = 100_000.0;
/// A joint state may lie this far outside the joint limits (rad, 5°) before it is refused: the
/// encoders' view of a robot that an external force pushed slightly past a soft limit.
pub const JOINT_LIMIT_MARGIN_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;
/// No joint of an industrial arm turns faster than this (rad/s; a UR's wrist: 3.14).
pub const MAX_JOINT_SPEED_RAD_S: f64 = 10.0;

/// Why a tracker sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SampleReject {
    /// The tracker marked it invalid (the marker was occluded).
    #[error("occluded (valid = 0)")]
    Occluded,
    /// A position or quaternion component is NaN or infinite.
    #[error("non-finite position or quaternion")]
    NonFinite,
    /// The position is beyond any cell.
    #[error("position beyond 100 m")]
    OutOfRange,
    /// The quaternion is not a unit quaternion (within [`QUATERNION_NORM_TOL`]).
    #[error("not a unit quaternion")]
    NotUnit,
    /// The exposure lies in the future beyond [`CLOCK_SKEW_NS`].
    #[error("exposure in the future")]
    Future,
    /// The exposure is not after the previous accepted sample's (a repeat or a replay).
    #[error("exposure not after the previous sample's")]
    OutOfOrder,
    /// Older than the receiver's sample-age limit.
    #[error("older than the sample-age limit")]
    Stale,
}

/// Freshness by a tracker source's own counters: a frame whose number or exposure stamp does not
/// advance past the last one accepted is a repeat or a replay, whatever its arrival time (which a
/// bridge would otherwise turn into a fresh exposure). A source that restarted (its counters
/// reset) is followed again after [`SourceOrder::RESTART_AFTER`] frames in a row that advance
/// among themselves but not past the old ones (so is a source after one frame stamped far ahead).
#[derive(Debug, Clone, Copy, Default)]
pub struct SourceOrder {
    last: Option<(u64, u64)>,
    behind: Option<(u64, u64)>,
    behind_run: u32,
    /// Frames refused as not advancing.
    pub refused: u64,
    /// Restarts followed.
    pub restarts: u64,
}

impl SourceOrder {
    /// Frames in a row, advancing among themselves, that make a restart believed (or a glitch of
    /// the source's clock forgotten): 20, a sixth of a second at 120 Hz, inside the controller's
    /// 300 ms stale limit.
    pub const RESTART_AFTER: u32 = 20;

    /// Whether the frame `(number, exposure)` (the source's own counter and clock) is new.
    pub fn accept(&mut self, number: u64, exposure: u64) -> bool {
        let advances = |from: Option<(u64, u64)>| from.is_none_or(|(n, e)| number > n && exposure > e);
        if advances(self.last) {
            self.last = Some((number, exposure));
            (self.behind, self.behind_run) = (None, 0);
            return true;
        }
        self.refused += 1;
        self.behind_run = if advances(self.behind) { self.behind_run + 1 } else { 1 };
        self.behind = Some((number, exposure));
        if self.behind_run >= Self::RESTART_AFTER {
            self.restarts += 1;
            self.last = Some((number, exposure));
            (self.behind, self.behind_run) = (None, 0);
        }
        false
    }
}

impl SampleReject {
    /// Every reason, in the order of [`SampleReject::index`].
    pub const ALL: [SampleReject; 7] = [
        SampleReject::Occluded,
        SampleReject::NonFinite,
        SampleReject::OutOfRange,
        SampleReject::NotUnit,
        SampleReject::Future,
        SampleReject::OutOfOrder,
        SampleReject::Stale,
    ];

    /// A stable index for counters (0 … 6).
    pub fn index(self) -> usize {
        self as usize
    }

    /// A stable snake_case name (reports).
    pub fn name(self) -> &'static str {
        match self {
            SampleReject::Occluded => "occluded",
            SampleReject::NonFinite => "non_finite",
            SampleReject::OutOfRange => "out_of_range",
            SampleReject::NotUnit => "not_unit",
            SampleReject::Future => "future",
            SampleReject::OutOfOrder => "out_of_order",
            SampleReject::Stale => "stale",
        }
    }
}

/// Why a joint state was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum StateReject {
    /// A joint position or velocity is NaN or infinite.
    #[error("non-finite joint {joint}")]
    NonFinite {
        /// 1-based joint.
        joint: u8,
    },
    /// A joint lies outside its limits by more than [`JOINT_LIMIT_MARGIN_RAD`].
    #[error("joint {joint} outside its limits")]
    OutOfLimits {
        /// 1-based joint.
        joint: u8,
    },
    /// A joint velocity beyond [`MAX_JOINT_SPEED_RAD_S`].
    #[error("joint {joint} faster than any arm")]
    TooFast {
        /// 1-based joint.
        joint: u8,
    },
}

impl StateReject {
    /// Stable names, in the order of [`StateReject::index`].
    pub const NAMES: [&'static str; 3] = ["non_finite", "out_of_limits", "too_fast"];

    /// A stable index for counters (0 … 2).
    pub fn index(self) -> usize {
        match self {
            StateReject::NonFinite { .. } => 0,
            StateReject::OutOfLimits { .. } => 1,
            StateReject::TooFast { .. } => 2,
        }
    }
}

/// Why a target (a pose to go to) was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum TargetReject {
    /// A position or quaternion component is NaN or infinite.
    #[error("non-finite position or quaternion")]
    NonFinite,
    /// The position is beyond any cell.
    #[error("position beyond 100 m")]
    OutOfRange,
    /// The quaternion is not a unit quaternion.
    #[error("not a unit quaternion")]
    NotUnit,
}

fn pose_ok(position_mm: &[f64; 3], wxyz: &[f64; 4]) -> Result<(), TargetReject> {
    if !position_mm.iter().chain(wxyz).all(|v| v.is_finite()) {
        return Err(TargetReject::NonFinite);
    }
    if !position_mm.iter().all(|v| v.abs() <= MAX_POSITION_MM) {
        return Err(TargetReject::OutOfRange);
    }
    let norm = wxyz.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !((norm - 1.0).abs() <= QUATERNION_NORM_TOL) {
        return Err(TargetReject::NotUnit);
    }
    Ok(())
}

/// A tracker sample received at `now_ns` (in the tracker's clock): valid, finite, a unit
/// quaternion, exposed neither in the future (beyond [`CLOCK_SKEW_NS`] and `ahead_ns` — the
/// allowance for a tracker clock not known yet to be ahead) nor at or before `last_exposure_ns`
/// (the previous accepted sample's), nor more than `max_age_ns` ago.
pub fn tracker_sample(
    s: &TrackerSample,
    now_ns: u64,
    last_exposure_ns: u64,
    max_age_ns: u64,
    ahead_ns: u64,
) -> Result<(), SampleReject> {
    if s.valid == 0 {
        return Err(SampleReject::Occluded);
    }
    pose_ok(&s.position_mm, &s.quaternion).map_err(|e| match e {
        TargetReject::NonFinite => SampleReject::NonFinite,
        TargetReject::OutOfRange => SampleReject::OutOfRange,
        TargetReject::NotUnit => SampleReject::NotUnit,
    })?;
    if s.exposure_ns > now_ns.saturating_add(CLOCK_SKEW_NS).saturating_add(ahead_ns) {
        return Err(SampleReject::Future);
    }
    if s.exposure_ns <= last_exposure_ns {
        return Err(SampleReject::OutOfOrder);
    }
    if now_ns.saturating_sub(s.exposure_ns) > max_age_ns {
        return Err(SampleReject::Stale);
    }
    Ok(())
}

/// A joint state (rad, rad/s): finite, within `limits_rad` plus [`JOINT_LIMIT_MARGIN_RAD`], and
/// slower than [`MAX_JOINT_SPEED_RAD_S`].
pub fn joint_state(q: &[f64; 6], qd: &[f64; 6], limits_rad: &[(f64, f64); 6]) -> Result<(), StateReject> {
    for j in 0..6 {
        let joint = j as u8 + 1;
        if !(q[j].is_finite() && qd[j].is_finite()) {
            return Err(StateReject::NonFinite { joint });
        }
        let (lo, hi) = limits_rad[j];
        if !(q[j] >= lo - JOINT_LIMIT_MARGIN_RAD && q[j] <= hi + JOINT_LIMIT_MARGIN_RAD) {
            return Err(StateReject::OutOfLimits { joint });
        }
        if !(qd[j].abs() <= MAX_JOINT_SPEED_RAD_S) {
            return Err(StateReject::TooFast { joint });
        }
    }
    Ok(())
}

/// A target's pose: finite, within reach of any cell, a unit quaternion.
pub fn target(t: &Target) -> Result<(), TargetReject> {
    pose_ok(&t.position_mm, &t.quaternion)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replayed_or_repeated_frame_is_refused_and_a_restarted_source_followed() {
        let mut o = SourceOrder::default();
        assert!(o.accept(10, 1000) && o.accept(11, 1010));
        assert!(!o.accept(11, 1010), "a repeat");
        assert!(!o.accept(5, 950), "a replay of an older frame");
        assert!(!o.accept(12, 1005), "a number that advances with a stamp that does not");
        assert!(o.accept(12, 1020));
        assert_eq!(o.refused, 3);
        // The source restarts: its counters begin again; after RESTART_AFTER in a row it is followed.
        let run = SourceOrder::RESTART_AFTER as u64;
        for k in 0..run - 1 {
            assert!(!o.accept(k, 10 + k));
        }
        assert!(!o.accept(run - 1, 10 + run - 1));
        assert_eq!(o.restarts, 1);
        assert!(o.accept(run, 10 + run), "followed after the restart");
    }
    use proptest::prelude::*;

    const NOW: u64 = 10_000_000_000;

    fn good() -> TrackerSample {
        TrackerSample {
            seq: 1,
            exposure_ns: NOW - 3_000_000,
            publish_ns: NOW,
            position_mm: [2000.0, 1000.0, 500.0],
            quaternion: [1.0, 0.0, 0.0, 0.0],
            valid: 1,
            reserved: 0,
        }
    }

    #[test]
    fn every_bad_sample_is_refused_with_its_reason() {
        let max_age = 100_000_000;
        assert_eq!(tracker_sample(&good(), NOW, 0, max_age, 0), Ok(()));
        let cases: [(TrackerSample, SampleReject); 9] = [
            (TrackerSample { valid: 0, ..good() }, SampleReject::Occluded),
            (TrackerSample { position_mm: [f64::NAN, 0.0, 0.0], ..good() }, SampleReject::NonFinite),
            (TrackerSample { position_mm: [f64::INFINITY, 0.0, 0.0], ..good() }, SampleReject::NonFinite),
            (TrackerSample { quaternion: [f64::NAN, 0.0, 0.0, 0.0], ..good() }, SampleReject::NonFinite),
            (TrackerSample { quaternion: [0.0; 4], ..good() }, SampleReject::NotUnit),
            (TrackerSample { quaternion: [1.01, 0.0, 0.0, 0.0], ..good() }, SampleReject::NotUnit),
            (TrackerSample { position_mm: [1e9, 0.0, 0.0], ..good() }, SampleReject::OutOfRange),
            (TrackerSample { exposure_ns: NOW + 2 * CLOCK_SKEW_NS, ..good() }, SampleReject::Future),
            (TrackerSample { exposure_ns: NOW - 2 * max_age, ..good() }, SampleReject::Stale),
        ];
        for (s, why) in cases {
            assert_eq!(tracker_sample(&s, NOW, 0, max_age, 0), Err(why), "{s:?}");
        }
        let s = good();
        assert_eq!(tracker_sample(&s, NOW, s.exposure_ns, max_age, 0), Err(SampleReject::OutOfOrder));
        assert_eq!(tracker_sample(&s, NOW, s.exposure_ns + 1, max_age, 0), Err(SampleReject::OutOfOrder));
        // A tracker clock that may be ahead: its allowance widens the future, not the age.
        let ahead = TrackerSample { exposure_ns: NOW + 2 * CLOCK_SKEW_NS, ..good() };
        assert_eq!(tracker_sample(&ahead, NOW, 0, max_age, 3 * CLOCK_SKEW_NS), Ok(()));
        assert_eq!(tracker_sample(&ahead, NOW, 0, max_age, CLOCK_SKEW_NS / 2), Err(SampleReject::Future));
        let old = TrackerSample { exposure_ns: NOW - max_age - 1, ..good() };
        assert_eq!(tracker_sample(&old, NOW, 0, max_age, 50 * max_age), Err(SampleReject::Stale));
        for (i, r) in SampleReject::ALL.iter().enumerate() {
            assert_eq!(r.index(), i);
        }
    }

    #[test]
    fn joint_states_and_targets() {
        let lim = [(-6.3, 6.3); 6];
        assert_eq!(joint_state(&[0.0; 6], &[0.0; 6], &lim), Ok(()));
        let mut q = [0.0; 6];
        q[2] = f64::NAN;
        assert_eq!(joint_state(&q, &[0.0; 6], &lim), Err(StateReject::NonFinite { joint: 3 }));
        q[2] = 7.0;
        assert_eq!(joint_state(&q, &[0.0; 6], &lim), Err(StateReject::OutOfLimits { joint: 3 }));
        let mut qd = [0.0; 6];
        qd[5] = -11.0;
        assert_eq!(joint_state(&[0.0; 6], &qd, &lim), Err(StateReject::TooFast { joint: 6 }));
        let t = Target { quaternion: [1.0, 0.0, 0.0, 0.0], ..Target::default() };
        assert_eq!(target(&t), Ok(()));
        assert_eq!(target(&Target { quaternion: [0.0; 4], ..t }), Err(TargetReject::NotUnit));
        assert_eq!(target(&Target { position_mm: [0.0, f64::NAN, 0.0], ..t }), Err(TargetReject::NonFinite));
    }

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(0.0),
            Just(1.0),
            -1e12..1e12f64,
            -2.0..2.0f64,
        ]
    }

    proptest! {
        /// Random and mutated-valid samples: never a panic, and nothing non-finite or non-unit
        /// passes.
        #[test]
        fn nothing_non_finite_passes(
            p in proptest::array::uniform3(any_f64()),
            q in proptest::array::uniform4(any_f64()),
            exposure in any::<u64>(),
            valid in 0u32..3,
            last in any::<u64>(),
            mutate in 0usize..8,
        ) {
            let mut s = TrackerSample { position_mm: p, quaternion: q, exposure_ns: exposure, valid, ..good() };
            if mutate < 7 {
                // A valid sample with one field replaced.
                let g = good();
                s = match mutate {
                    0 => TrackerSample { position_mm: p, ..g },
                    1 => TrackerSample { quaternion: q, ..g },
                    2 => TrackerSample { exposure_ns: exposure, ..g },
                    3 => TrackerSample { valid, ..g },
                    _ => g,
                };
            }
            if tracker_sample(&s, NOW, last.min(NOW), 100_000_000, 0).is_ok() {
                prop_assert!(s.position_mm.iter().chain(&s.quaternion).all(|v| v.is_finite()));
                let n = s.quaternion.iter().map(|v| v * v).sum::<f64>().sqrt();
                prop_assert!((n - 1.0).abs() <= QUATERNION_NORM_TOL);
                prop_assert!(s.exposure_ns <= NOW + CLOCK_SKEW_NS);
            }
        }

        #[test]
        fn joint_states_past_the_validator_are_finite(
            q in proptest::array::uniform6(any_f64()),
            qd in proptest::array::uniform6(any_f64()),
        ) {
            let lim = [(-6.3, 6.3); 6];
            if joint_state(&q, &qd, &lim).is_ok() {
                prop_assert!(q.iter().chain(&qd).all(|v| v.is_finite()));
            }
        }
    }
}
