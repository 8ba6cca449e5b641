//! The tracker's clock against the robot's, estimated online from the data: the offset (and its
//! drift) that best lays the tracker's motion over the motion the joint states and the model
//! predict.
//!
//! For a sample stamped `e` (tracker clock) the controller looks the joints up at robot time
//! `t = e − δ̂`. If the true offset is δ, the residual of the sample against the model there is
//! `r = b − v·(δ − δ̂)` (b: the model error, slowly varying; v: the marker's velocity the model
//! predicts at `t`). Differences of consecutive samples remove b: `Δr = −Δv·ε`, ε = δ − δ̂, so
//! every change of velocity (a move starting, stopping, turning) measures ε. Pairs across a
//! joint starting to move or reversing are left out (the lost motion is taken up there, which the
//! encoders do not see). ε is estimated per block of [`BLOCK_NS`] by least squares, with its variance from the
//! block's own residuals; blocks precise to [`BLOCK_SIGMA_NS`] are kept, and a weighted line
//! through the last [`WINDOW_NS`] of them (the offset and its drift) gives δ̂ at any time.
//! Allocation-free, O(1) per sample and O([`BLOCKS`]) per block.

use nalgebra::Vector3;

/// Length of one estimation block (robot time, ns).
pub const BLOCK_NS: u64 = 1_000_000_000;
/// Blocks kept.
pub const BLOCKS: usize = 64;
/// Blocks older than this do not count (ns).
pub const WINDOW_NS: u64 = 60_000_000_000;
/// A block whose 1σ is above this is not used (ns); the others are weighted by their variance.
pub const BLOCK_SIGMA_NS: f64 = 2_000_000.0;
/// The drift is fitted once the blocks span this long (ns); before, the offset is their mean.
pub const DRIFT_SPAN_NS: f64 = 10e9;
/// Before an estimate, a tracker proven ahead is looked up this much before the bound (ns).
pub const LOOK_BACK_NS: f64 = 10_000_000.0;
/// No block is taken as more precise than this (ns).
pub const MIN_BLOCK_SIGMA_NS: f64 = 20_000.0;
/// Once the estimate is in use, a block this far from it (plus 5σ) is refused (ns).
pub const OUTLYING_NS: f64 = 1_000_000.0;
/// The estimate is used once its 1σ is this or less (ns); until then the prior holds.
pub const APPLY_SIGMA_NS: f64 = 250_000.0;
/// Largest drift believed (1000 ppm).
pub const MAX_DRIFT: f64 = 1e-3;
/// Every sample is paired with the newest one at least this much earlier (ns): a velocity
/// change shows over a servo's time constant, while the noise of a difference is the same at
/// any spacing.
pub const PAIR_NS: u64 = 25_000_000;
/// Recent samples kept for pairing.
const RECENT: usize = 64;

#[derive(Debug, Clone, Copy, Default)]
struct Block {
    t_ns: f64,
    delta_ns: f64,
    w: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Recent {
    t_ns: u64,
    r: Vector3<f64>,
    v: Vector3<f64>,
    /// Joint reversals before it.
    epoch: u64,
}

/// The online estimate of the tracker clock's offset from the robot's.
#[derive(Debug, Clone)]
pub struct ClockEstimator {
    max_ns: f64,
    recent: [Recent; RECENT],
    recent_head: usize,
    recent_len: usize,
    /// Every joint's motion (−1, 0 at rest, 1; with hysteresis), and the starts and reversals
    /// so far.
    dir: [i8; 6],
    epoch: u64,
    sxy: f64,
    sxx: f64,
    srr: f64,
    n: u32,
    block_start_ns: u64,
    blocks: [Block; BLOCKS],
    head: usize,
    len: usize,
    /// δ̂(t) = a + b·(t − t_ref).
    a_ns: f64,
    b: f64,
    t_ref_ns: f64,
    used_blocks: usize,
    /// Blocks refused as far from the estimate in use.
    refused: usize,
    /// 1σ of the offset's estimate (ns; infinite before any block).
    sigma_ns: f64,
    prior_ns: f64,
    /// What the arrivals prove: an exposure is never after its arrival, so the offset is at
    /// least the largest `stamp − arrival` seen (ns).
    lower_bound_ns: f64,
}

impl ClockEstimator {
    /// An estimator starting from `prior_ns` (the offset assumed before any data), bounded by
    /// ±`max_ns`.
    pub fn new(prior_ns: f64, max_ns: f64) -> Self {
        Self {
            max_ns,
            recent: [Recent::default(); RECENT],
            recent_head: 0,
            recent_len: 0,
            dir: [0; 6],
            epoch: 0,
            sxy: 0.0,
            sxx: 0.0,
            srr: 0.0,
            n: 0,
            block_start_ns: 0,
            blocks: [Block::default(); BLOCKS],
            head: 0,
            len: 0,
            a_ns: prior_ns.clamp(-max_ns, max_ns),
            b: 0.0,
            t_ref_ns: 0.0,
            used_blocks: 0,
            refused: 0,
            sigma_ns: f64::INFINITY,
            prior_ns: prior_ns.clamp(-max_ns, max_ns),
            lower_bound_ns: f64::NEG_INFINITY,
        }
    }

    /// The estimated offset (tracker − robot, ns) at robot time `t_ns`: the prior until the
    /// estimate is precise to [`APPLY_SIGMA_NS`].
    pub fn offset_ns(&self, t_ns: u64) -> f64 {
        if !(self.sigma_ns <= APPLY_SIGMA_NS) {
            // Not below what the arrivals prove: a tracker ahead of the prior by more than its
            // latency would be looked up in the robot's future, and never learnt from. Then look
            // a little further back than the bound (the latency is not known yet; the motion
            // finds the rest).
            if self.lower_bound_ns > self.prior_ns {
                return (self.lower_bound_ns + LOOK_BACK_NS).min(self.max_ns);
            }
            return self.prior_ns;
        }
        // The intercept is bounded (in `fit`), the drift is not: a free-running clock keeps going.
        self.a_ns + self.b * (t_ns as f64 - self.t_ref_ns)
    }

    /// A valid sample stamped `stamp_ns` (tracker clock) arrived at `arrival_ns` (robot clock).
    pub fn arrived(&mut self, stamp_ns: u64, arrival_ns: u64) {
        let d = stamp_ns as f64 - arrival_ns as f64;
        if d > self.lower_bound_ns {
            self.lower_bound_ns = d;
        }
    }

    /// Blocks refused as far from the estimate in use.
    pub fn refused_blocks(&self) -> usize {
        self.refused
    }

    /// Whether the estimate is in use (precise enough), not the prior.
    pub fn applied(&self) -> bool {
        self.sigma_ns <= APPLY_SIGMA_NS
    }

    /// The estimated drift (ppm).
    pub fn drift_ppm(&self) -> f64 {
        if self.applied() { self.b * 1e6 } else { 0.0 }
    }

    /// Blocks the estimate rests on (0: the prior).
    pub fn blocks(&self) -> usize {
        self.used_blocks
    }

    /// 1σ of the offset's estimate (ns; infinite before any block): from the blocks' variances,
    /// scaled up by their scatter about the fitted line where that is larger.
    pub fn sigma_ns(&self) -> f64 {
        self.sigma_ns
    }

    /// The robot time of a tracker stamp.
    pub fn robot_time(&self, stamp_ns: u64) -> u64 {
        let t = stamp_ns as f64 - self.offset_ns(stamp_ns);
        if t >= 1.0 { t as u64 } else { 1 }
    }

    /// One sample at robot time `t_ns` (looked up with the current estimate): its residual
    /// against the model `r` (mm), the model's marker velocity there `v` (mm/s) and the joint
    /// velocities `qd` (rad/s).
    pub fn observe(&mut self, t_ns: u64, r: Vector3<f64>, v: Vector3<f64>, qd: [f64; 6]) {
        if !(r.iter().chain(v.iter()).chain(qd.iter()).all(|x| x.is_finite())) {
            return;
        }
        for (d, &v) in self.dir.iter_mut().zip(qd.iter()) {
            // Moving above 2 mrad/s, at rest below 0.5 (no flicker in between).
            let now = match *d {
                0 if v > 2e-3 => 1,
                0 if v < -2e-3 => -1,
                d if d != 0 && v.abs() < 0.5e-3 => 0,
                d if d > 0 && v < -2e-3 => -1,
                d if d < 0 && v > 2e-3 => 1,
                d => d,
            };
            if now != 0 && now != *d {
                self.epoch += 1; // a start or a reversal: the play is taken up
            }
            *d = now;
        }
        if self.block_start_ns == 0 {
            self.block_start_ns = t_ns;
        }
        // The newest earlier sample at least PAIR_NS before, with no reversal in between.
        let partner = (0..self.recent_len)
            .map(|k| &self.recent[(self.recent_head + RECENT - 1 - k) % RECENT])
            .find(|p| p.t_ns.saturating_add(PAIR_NS) <= t_ns)
            .filter(|p| t_ns - p.t_ns <= 4 * PAIR_NS && p.epoch == self.epoch)
            .copied();
        if let Some(p) = partner {
            let (dr, dv) = (r - p.r, v - p.v);
            self.sxy += dv.dot(&dr);
            self.sxx += dv.norm_squared();
            self.srr += dr.norm_squared();
            self.n += 1;
        }
        self.recent[self.recent_head] = Recent { t_ns, r, v, epoch: self.epoch };
        self.recent_head = (self.recent_head + 1) % RECENT;
        self.recent_len = (self.recent_len + 1).min(RECENT);
        if t_ns.saturating_sub(self.block_start_ns) >= BLOCK_NS {
            self.close_block(t_ns);
        }
    }

    fn close_block(&mut self, t_ns: u64) {
        let mid = 0.5 * (self.block_start_ns as f64 + t_ns as f64);
        if self.n >= 5 && self.sxx > 0.0 {
            // ε in seconds (v in mm/s); its variance from the block's residuals.
            let eps_s = -self.sxy / self.sxx;
            let rss = (self.srr - self.sxy * self.sxy / self.sxx).max(0.0);
            let var_s = rss / (3.0 * self.n as f64 - 1.0) / self.sxx;
            // A block is never more precise than 20 µs (its pairs share samples, the model is
            // not exact): no single block can dominate.
            let (eps_ns, sigma_ns) = (eps_s * 1e9, (var_s.sqrt() * 1e9).max(MIN_BLOCK_SIGMA_NS));
            // Once the estimate is in use, a block far from it is refused (a jump, or a forged
            // stream, does not move it).
            let outlying = self.applied() && !(eps_ns.abs() <= OUTLYING_NS + 5.0 * sigma_ns);
            if sigma_ns <= BLOCK_SIGMA_NS && eps_ns.abs() <= self.max_ns && !outlying {
                let delta = self.offset_ns(mid as u64) + eps_ns;
                self.blocks[self.head] = Block { t_ns: mid, delta_ns: delta, w: 1.0 / (sigma_ns * sigma_ns).max(1.0) };
                self.head = (self.head + 1) % BLOCKS;
                self.len = (self.len + 1).min(BLOCKS);
                self.fit(t_ns as f64);
                // The lookups change with the fit: no pair spans the change.
                self.epoch += 1;
            } else if outlying {
                self.refused += 1;
            }
        }
        self.sxy = 0.0;
        self.sxx = 0.0;
        self.srr = 0.0;
        self.n = 0;
        self.block_start_ns = t_ns;
    }

    /// The weighted line through the recent blocks (their mean until they span long enough).
    fn fit(&mut self, now_ns: f64) {
        let recent = || self.blocks[..self.len].iter().filter(|b| now_ns - b.t_ns <= WINDOW_NS as f64);
        let (mut sw, mut st, mut sd, mut count) = (0.0, 0.0, 0.0, 0usize);
        let (mut t_min, mut t_max) = (f64::INFINITY, f64::NEG_INFINITY);
        for b in recent() {
            sw += b.w;
            st += b.w * b.t_ns;
            sd += b.w * b.delta_ns;
            count += 1;
            t_min = t_min.min(b.t_ns);
            t_max = t_max.max(b.t_ns);
        }
        if !(sw > 0.0) {
            return;
        }
        let (t_bar, d_bar) = (st / sw, sd / sw);
        let mut slope = self.b;
        if t_max - t_min >= DRIFT_SPAN_NS && count >= 3 {
            let (mut stt, mut std) = (0.0, 0.0);
            for b in recent() {
                stt += b.w * (b.t_ns - t_bar) * (b.t_ns - t_bar);
                std += b.w * (b.t_ns - t_bar) * (b.delta_ns - d_bar);
            }
            if stt > 0.0 {
                slope = (std / stt).clamp(-MAX_DRIFT, MAX_DRIFT);
            }
        }
        // The blocks' own scatter about the line, where it exceeds their stated variances
        // (neighbouring pairs share samples: the stated variances are optimistic).
        let fitted = if t_max - t_min >= DRIFT_SPAN_NS && count >= 3 { 2 } else { 1 };
        let chi2: f64 = recent().map(|b| b.w * (b.delta_ns - d_bar - slope * (b.t_ns - t_bar)).powi(2)).sum();
        let scale = if count > fitted { (chi2 / (count - fitted) as f64).max(1.0) } else { 1.0 };
        // The offset now is bounded; its drift carries it on.
        self.a_ns = (d_bar + slope * (now_ns - t_bar)).clamp(-self.max_ns, self.max_ns) - slope * (now_ns - t_bar);
        self.b = slope;
        self.t_ref_ns = t_bar;
        self.used_blocks = count;
        self.sigma_ns = (scale / sw).sqrt();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A marker moving back and forth along x (velocity changing every 0.3 s), seen by a tracker
    /// whose clock is 2 ms ahead and 50 ppm fast, with 0.02 mm noise: the estimate comes within
    /// 0.1 ms of the true offset and finds the drift.
    #[test]
    fn offset_and_drift_are_found_from_the_motion() {
        let (offset0, drift) = (2e6, 50e-6);
        let mut est = ClockEstimator::new(0.0, 50e6);
        let mut rng = 12345u64;
        let mut noise = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng as f64 / u64::MAX as f64 - 0.5) * 0.07 // ±0.035: σ ≈ 0.02 mm
        };
        // Trajectory: x(t) smooth, speeds changing: 100 mm/s · sin(2π t / 0.6 s).
        let x = |t: f64| -100.0 * 0.6 / std::f64::consts::TAU * (std::f64::consts::TAU * t / 0.6).cos();
        let vx = |t: f64| 100.0 * (std::f64::consts::TAU * t / 0.6).sin();
        let t0 = 1_000_000_000u64;
        let mut t = t0;
        while t < t0 + 40_000_000_000 {
            t += 10_000_000; // 100 Hz
            let true_offset = offset0 + drift * (t - t0) as f64;
            let stamp = t as f64 + true_offset;
            let looked = est.robot_time(stamp as u64);
            let ts = |u: u64| (u as f64 - t0 as f64) * 1e-9;
            // Measured at the true time; predicted at the looked-up one.
            let r = Vector3::new(x(ts(t)) - x(ts(looked)) + noise(), noise(), noise());
            let v = Vector3::new(vx(ts(looked)), 0.0, 0.0);
            est.observe(looked, r, v, [0.0; 6]);
        }
        let truth = offset0 + drift * (t - t0) as f64;
        let got = est.offset_ns(t);
        assert!((got - truth).abs() < 0.1e6, "offset {got} ns, true {truth} ns");
        assert!((est.drift_ppm() - 50.0).abs() < 10.0, "drift {} ppm", est.drift_ppm());
        assert!(est.blocks() >= 30);
    }

    /// At rest there is nothing to learn from: the prior stays.
    #[test]
    fn at_rest_the_prior_stays() {
        let mut est = ClockEstimator::new(1e6, 50e6);
        for k in 0..5000u64 {
            est.observe(1_000_000_000 + k * 10_000_000, Vector3::new(0.01, 0.0, 0.0), Vector3::zeros(), [0.0; 6]);
        }
        assert_eq!(est.offset_ns(2_000_000_000), 1e6);
        assert_eq!(est.blocks(), 0);
    }
}
