//! What the controller tells about itself: program, correction, round, branch, phase, refusals.

use super::{Config, Controller, Phase, PushError, REJECT_SLOTS};
use nalgebra::Vector6;
use truepose_bus::status;
use truepose_ik::Branch;
use truepose_model::Pose;

impl Controller<'_> {
    /// The current correction: translation (mm) and rotation vector (rad), tracker frame.
    pub fn correction(&self) -> Vector6<f64> {
        self.correction
    }

    /// The tracker clock's estimated offset from the robot's (ns, positive: the tracker is
    /// ahead) at robot time `t_ns`, its drift (ppm) and the blocks of motion it rests on (0: the
    /// clocks are taken to agree).
    pub fn tracker_clock(&self, t_ns: u64) -> (f64, f64, usize) {
        (self.clock.offset_ns(t_ns), self.clock.drift_ppm(), self.clock.blocks())
    }

    /// 1σ of the tracker clock's offset estimate at robot time `t_ns` (ns; infinite before any
    /// block of motion), and whether the estimate is in use (else the clocks are taken to agree).
    pub fn tracker_clock_sigma_ns(&self, t_ns: u64) -> (f64, bool) {
        (self.clock.sigma_at(t_ns), self.clock.applied())
    }

    /// The tracker clock's estimator (its refused blocks, its restarts).
    pub fn tracker_clock_estimator(&self) -> &super::ClockEstimator {
        &self.clock
    }

    /// Path mode: how far along the current segment the reference is (0 … 1).
    pub fn path_progress(&self) -> f64 {
        self.along
    }

    /// Index of the current target.
    pub fn target_index(&self) -> usize {
        self.index
    }

    /// The settings.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Targets received so far.
    pub fn program_len(&self) -> usize {
        self.program.len()
    }

    /// Appends a target to a streamed program; `last` marks the program complete.
    ///
    /// # Real-time
    /// Allocation-free: the capacity was fixed by [`Controller::streaming`].
    pub fn push_target(&mut self, target: Pose, last: bool) -> Result<(), PushError> {
        if self.complete {
            return Err(PushError::Complete);
        }
        if self.program.len() == self.program.capacity() {
            return Err(PushError::Full(self.program.capacity()));
        }
        self.program.push(target);
        self.complete = last;
        Ok(())
    }

    /// The current target's last measured tool error (mm, deg), if any yet.
    pub fn last_error(&self) -> Option<(f64, f64)> {
        self.last_error
    }

    /// Current correction round.
    pub fn round(&self) -> u32 {
        self.round
    }

    /// Tracker samples refused so far, by reason (`SampleReject::ALL` order, then outliers
    /// in [`OUTLIER_SLOT`]), and joint states refused, by `StateReject::index`.
    pub fn rejections(&self) -> ([u64; REJECT_SLOTS], [u64; 3]) {
        (self.rejected_samples, self.rejected_states)
    }

    /// When the last valid tracker sample arrived (ns; 0: none yet).
    pub fn last_sample_ns(&self) -> u64 {
        self.last_fresh_ns
    }

    /// The joint limits of the model (rad).
    pub fn limits(&self) -> [(f64, f64); 6] {
        self.limits
    }

    /// The IK branch in use: the given one, or the one chosen for the first target (nearest to
    /// the robot's joints); `None` before the first solve without one.
    pub fn branch(&self) -> Option<Branch> {
        self.branch
    }

    /// The phase as [`status`]'s `PHASE_*` code.
    pub fn phase_code(&self) -> u32 {
        match self.phase {
            _ if self.q_sent.is_none() && self.phase != Phase::Faulted && self.phase != Phase::Done => {
                status::PHASE_STARTING
            }
            Phase::Moving => status::PHASE_MOVING,
            Phase::Measuring => status::PHASE_MEASURING,
            Phase::Tracking => status::PHASE_TRACKING,
            Phase::Waiting => status::PHASE_WAITING,
            Phase::Done => status::PHASE_DONE,
            Phase::Faulted => status::PHASE_FAULTED,
        }
    }
}
