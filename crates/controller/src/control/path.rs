//! Path mode: the targets are waypoints followed at constant speed while every tracker sample
//! updates the correction through a first-order filter (see [`super::Mode::Path`]).

use super::{Controller, Event, Phase, TargetReport};
use truepose_bus::TrackerSample;
use truepose_model::Pose;
use truepose_model::pose::{pose_error, pose_from_wxyz};

impl Controller<'_> {
    /// Path mode: one sample updates the correction towards the model error it shows
    /// (first-order filter with time constant `path_tau_ns`, bounded, outliers rejected).
    /// `t` is the exposure in the robot's time.
    pub(super) fn path_feedback(&mut self, s: &TrackerSample, t: u64, now_ns: u64) {
        if !self.cfg.feedback {
            return;
        }
        // The robot moves: the joints at the exposure, interpolated between joint states.
        let Some(q) = self.history.interpolated(t, 3_000_000) else { return };
        let model_tool = self.solver.model().tracker_from_marker(&q) * self.marker_from_tool;
        let measured = pose_from_wxyz(s.position_mm, s.quaternion) * self.marker_from_tool;
        // The correction that would make this sample right, and how far it is from the current one.
        let e = pose_error(&model_tool, &measured);
        let innovation = e - self.correction;
        let (ip, ir) = (innovation.fixed_rows::<3>(0).norm(), innovation.fixed_rows::<3>(3).norm().to_degrees());
        // A jump the joints cannot explain, in position or in rotation, is an outlier.
        if !(ip <= self.cfg.outlier_mm) || !(ir <= self.cfg.clamp_deg) {
            self.reject_outlier();
            return;
        }
        let dt = if self.last_used_exposure_ns == 0 {
            self.cfg.path_tau_ns
        } else {
            t.saturating_sub(self.last_used_exposure_ns).min(self.cfg.path_tau_ns)
        };
        let alpha = 1.0 - (-(dt as f64) / self.cfg.path_tau_ns.max(1) as f64).exp();
        self.set_correction(self.correction + innovation * alpha);
        self.last_error = Some((ip, ir));
        self.last_used_ns = now_ns;
        self.last_used_exposure_ns = t;
        self.used_this_cycle_ns = t;
    }

    /// Path mode: the reference on the current segment.
    pub(super) fn path_reference(&self) -> Pose {
        let (a, b) = (&self.program[self.index], &self.program[self.index + 1]);
        let p = a.translation.vector.lerp(&b.translation.vector, self.along);
        Pose::from_parts(p.into(), a.rotation.slerp(&b.rotation, self.along))
    }

    /// Path mode: time the segment from `i` to `i + 1` takes (s).
    pub(super) fn segment_duration_s(&self, i: usize) -> f64 {
        let (a, b) = (&self.program[i], &self.program[i + 1]);
        let l = (b.translation.vector - a.translation.vector).norm();
        let angle = (b.rotation * a.rotation.inverse()).angle().to_degrees();
        (l / self.cfg.path_speed_mm_s).max(angle / self.cfg.path_speed_deg_s)
    }

    /// Path mode: advances along the path by the time since the last tick (at most one waypoint
    /// per cycle) and solves the corrected reference; returns the event of this cycle.
    pub(super) fn track(&mut self, now_ns: u64, dt: f64, feedback_ok: bool) -> Option<Event> {
        if !feedback_ok {
            self.frozen |= self.cfg.feedback;
        }
        let mut event = None;
        if self.index + 1 < self.program.len() {
            let d = self.segment_duration_s(self.index);
            self.along = if d > 0.0 { self.along + dt / d } else { 1.0 };
            if self.along >= 1.0 {
                self.along = 0.0;
                self.index += 1;
                let report = TargetReport {
                    index: self.index,
                    rounds: 0,
                    converged: feedback_ok,
                    frozen: self.frozen,
                    error_mm: self.last_error.map(|e| e.0),
                    error_deg: self.last_error.map(|e| e.1),
                    done_ns: now_ns,
                    correction_mm: [self.correction[0], self.correction[1], self.correction[2]],
                };
                self.frozen = false;
                if self.index + 1 >= self.program.len() && self.complete {
                    // The last waypoint: a static target again (settle, and converge with feedback).
                    self.phase = Phase::Moving;
                    self.round = 0;
                    self.last_error = None;
                    self.request_goal(now_ns);
                    return None;
                }
                self.finished = Some(report);
                event = Some(Event::TargetDone(report));
            }
        }
        let reference =
            if self.index + 1 < self.program.len() { self.path_reference() } else { self.program[self.index] };
        self.request(reference, now_ns);
        event
    }
}
