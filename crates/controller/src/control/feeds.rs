//! The controller's inputs: joint states and tracker samples, each through its validator
//! (`truepose_bus::validate`) — a refused one is counted and never used — and the tracker's
//! liveness.

use super::{Controller, OUTLIER_SLOT, Phase};
use nalgebra::{Quaternion, SVector, Vector3};
use truepose_bus::validate;
use truepose_bus::{TrackerSample, status};

impl Controller<'_> {
    /// Feeds a joint state.
    ///
    /// # Real-time
    /// Allocation-free, O(1).
    /// Returns whether the state passed the joint-state validator (a refused one is counted and
    /// never used).
    pub fn on_joint_state(&mut self, stamp_ns: u64, q: SVector<f64, 6>, qd: SVector<f64, 6>) -> bool {
        if let Err(r) = validate::joint_state(&q.into(), &qd.into(), &self.limits) {
            self.rejected_states[r.index()] += 1;
            return false;
        }
        self.history.push(stamp_ns, q);
        self.q_state = Some(q);
        self.qd_state = qd;
        true
    }

    /// Marks the tracker publisher dead (or alive again).
    pub fn set_tracker_dead(&mut self, dead: bool) {
        self.tracker_dead = dead;
    }

    /// Feeds a tracker sample received at `now_ns`.
    ///
    /// # Real-time
    /// Allocation-free; O(history) for the exposure match.
    pub fn on_tracker(&mut self, s: &TrackerSample, now_ns: u64) {
        if let Err(r) = validate::tracker_sample(s, now_ns, self.seen_exposure_ns, self.cfg.max_sample_age_ns) {
            // Occluded, non-finite, not a unit quaternion, from the future, a repeat or stale:
            // counted, never used, and it keeps nothing fresh.
            self.rejected_samples[r.index()] += 1;
            return;
        }
        self.seen_exposure_ns = s.exposure_ns;
        self.has_sample = true;
        self.last_fresh_ns = now_ns;
        if self.phase == Phase::Tracking {
            self.path_feedback(s, now_ns);
            return;
        }
        if self.phase != Phase::Measuring || s.exposure_ns < self.measuring_since_ns {
            return;
        }
        // The robot must have been at the settled goal when the picture was taken.
        match self.history.at(s.exposure_ns) {
            Some((q, dt)) if dt < 20_000_000 && (q - self.q_goal).amax() <= 10.0 * self.cfg.settle_rad => {}
            _ => return,
        }
        let p = Vector3::from(s.position_mm);
        // Far from where the calibrated model puts the marker (beyond what the correction may
        // ever hold): a wrong sample, not a robot error.
        let predicted = self.solver.model().tracker_from_marker(&self.q_goal).translation.vector;
        if !((p - predicted).norm() <= self.cfg.clamp_mm + self.cfg.outlier_mm)
            || self.mean.position().is_some_and(|m| !((p - m).norm() <= self.cfg.outlier_mm))
        {
            self.reject_outlier();
            return;
        }
        let [w, x, y, z] = s.quaternion;
        self.mean.add(p, Quaternion::new(w, x, y, z));
        self.last_used_ns = now_ns;
        self.last_used_exposure_ns = s.exposure_ns;
        self.used_this_cycle_ns = s.exposure_ns;
    }

    pub(super) fn reject_outlier(&mut self) {
        self.cycle_flags |= status::OUTLIER_REJECTED;
        self.rejected_samples[OUTLIER_SLOT] += 1;
    }
}
