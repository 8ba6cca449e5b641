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
//! Once in use, a block far from the estimate is refused; [`RELEARN_AFTER`] of them in a row, or
//! an arrival that proves the estimate too small, and it is learnt again: a wrong estimate (or a
//! tracker whose clock jumped) does not hold for the rest of the run.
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
/// What is known of the drift before any data (1σ, dimensionless: 50 ppm — a quartz clock's
/// tolerance is tens of ppm); the blocks' slope is drawn towards zero by it.
pub const DRIFT_PRIOR: f64 = 50e-6;
/// Before an estimate, a tracker proven ahead is looked up this much before the bound (ns).
pub const LOOK_BACK_NS: f64 = 10_000_000.0;
/// No block is taken as more precise than this (ns).
pub const MIN_BLOCK_SIGMA_NS: f64 = 20_000.0;
/// Once the estimate is in use, a block this far from it (plus 5σ) is refused (ns).
pub const OUTLYING_NS: f64 = 1_000_000.0;
/// This many blocks refused in a row, or an arrival proving the estimate [`OUTLYING_NS`] too
/// small, and the estimate is dropped and learnt again from the prior (the tracker's clock
/// jumped — a restart — or the estimate was wrong: it must not hold for the rest of the run).
pub const RELEARN_AFTER: u32 = 5;
/// Arrivals in a row proving the estimate in use [`OUTLYING_NS`] too small before it is learnt
/// again.
pub const PROOFS: u32 = 5;
/// A move of the lookups (before the estimate is in use) this small keeps the block (ns).
pub const LOOKUP_MOVE_NS: f64 = 50_000.0;
/// The estimate is used once its 1σ is this or less (ns) from at least [`APPLY_BLOCKS`] blocks
/// (a block's own variance is not proof: their scatter is); until then the prior holds. Once in
/// use it stays in use (its 1σ may grow as it is extrapolated) until it is learnt again.
pub const APPLY_SIGMA_NS: f64 = 250_000.0;
/// Blocks needed before the estimate is used.
pub const APPLY_BLOCKS: usize = 3;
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
    /// Blocks refused as far from the estimate in use, in all and in a row.
    refused: usize,
    refused_run: u32,
    /// Arrivals in a row proving the estimate in use wrong.
    proofs: u32,
    /// Times the estimate was dropped and learnt again.
    restarts: usize,
    /// 1σ of the offset's estimate (ns; infinite before any block).
    sigma_ns: f64,
    /// Whether the estimate is used instead of the prior.
    in_use: bool,
    /// The last fit's variance at its mean time (ns²) and the slope's information (1/σ²).
    var0_ns2: f64,
    info: f64,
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
            refused_run: 0,
            proofs: 0,
            restarts: 0,
            sigma_ns: f64::INFINITY,
            in_use: false,
            var0_ns2: f64::INFINITY,
            info: 1.0 / (DRIFT_PRIOR * DRIFT_PRIOR),
            prior_ns: prior_ns.clamp(-max_ns, max_ns),
            lower_bound_ns: f64::NEG_INFINITY,
        }
    }

    /// The estimated offset (tracker − robot, ns) at robot time `t_ns`: the prior until the
    /// estimate is in use ([`APPLY_SIGMA_NS`], [`APPLY_BLOCKS`]).
    pub fn offset_ns(&self, t_ns: u64) -> f64 {
        if !self.in_use {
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

    /// A valid sample stamped `stamp_ns` (tracker clock) was received at `arrival_ns` (robot
    /// clock). `arrival_ns` must not be before the sample was published (read the clock after
    /// taking the sample, not at the start of a poll: a sample published during the poll would
    /// prove an offset larger than the truth, and the lookups would follow it).
    pub fn arrived(&mut self, stamp_ns: u64, arrival_ns: u64) {
        let d = stamp_ns as f64 - arrival_ns as f64;
        // Beyond the believed bound it is not a clock (a broken or forged stamp): it proves nothing.
        if !(d.abs() <= self.max_ns) {
            return;
        }
        if self.in_use {
            // An exposure after its arrival by the estimate proves the estimate wrong; PROOFS in
            // a row (not one stray stamp), and it is learnt again.
            if !(d <= self.offset_ns(arrival_ns) + OUTLYING_NS) {
                self.proofs += 1;
                if self.proofs >= PROOFS {
                    self.relearn();
                    self.lower_bound_ns = d;
                }
                return;
            }
            self.proofs = 0;
        }
        if d > self.lower_bound_ns {
            let before = self.offset_ns(arrival_ns);
            self.lower_bound_ns = d;
            // The lookups moved: the block so far, measured against the old ones, is dropped.
            if !self.in_use && !((self.offset_ns(arrival_ns) - before).abs() <= LOOKUP_MOVE_NS) {
                self.restart_block();
            }
        }
    }

    /// Times the estimate was dropped and learnt again ([`RELEARN_AFTER`]).
    pub fn restarts(&self) -> usize {
        self.restarts
    }

    /// Drops the current block's sums; no pair spans the restart.
    fn restart_block(&mut self) {
        self.sxy = 0.0;
        self.sxx = 0.0;
        self.srr = 0.0;
        self.n = 0;
        self.block_start_ns = 0;
        self.epoch += 1;
    }

    /// Drops the estimate: learnt again from the prior (and the arrivals' bound).
    fn relearn(&mut self) {
        self.len = 0;
        self.head = 0;
        self.used_blocks = 0;
        self.sigma_ns = f64::INFINITY;
        self.var0_ns2 = f64::INFINITY;
        self.in_use = false;
        self.a_ns = self.prior_ns;
        self.b = 0.0;
        self.refused_run = 0;
        self.proofs = 0;
        self.restarts += 1;
        // The bound of a clock that jumped back no longer holds: the arrivals set it again.
        self.lower_bound_ns = f64::NEG_INFINITY;
        self.restart_block();
    }

    /// Blocks refused as far from the estimate in use.
    pub fn refused_blocks(&self) -> usize {
        self.refused
    }

    /// Whether the estimate is in use (precise enough), not the prior.
    pub fn applied(&self) -> bool {
        self.in_use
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

    /// 1σ of the offset's estimate at robot time `t_ns` (ns; infinite before any block): the
    /// last fit's, its drift's uncertainty carried to `t_ns`.
    pub fn sigma_at(&self, t_ns: u64) -> f64 {
        (self.var0_ns2 + (t_ns as f64 - self.t_ref_ns).powi(2) / self.info).sqrt()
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
            // A block too vague, beyond the bound or not finite teaches nothing, and counts for
            // nothing below.
            let usable = sigma_ns <= BLOCK_SIGMA_NS && eps_ns.abs() <= self.max_ns && var_s.is_finite();
            // Once the estimate is in use, a block far from it is refused (a jump, or a forged
            // stream, does not move it); RELEARN_AFTER in a row and it is learnt again. Only a
            // block that agrees with the estimate ends such a run (a vague one does not).
            let outlying = self.applied() && !(eps_ns.abs() <= OUTLYING_NS + 5.0 * sigma_ns);
            let agrees = eps_ns.abs() <= 3.0 * (sigma_ns * sigma_ns + self.sigma_ns * self.sigma_ns).sqrt();
            if usable && !outlying {
                let delta = self.offset_ns(mid as u64) + eps_ns;
                self.blocks[self.head] = Block { t_ns: mid, delta_ns: delta, w: 1.0 / (sigma_ns * sigma_ns).max(1.0) };
                self.head = (self.head + 1) % BLOCKS;
                self.len = (self.len + 1).min(BLOCKS);
                self.fit(t_ns as f64);
                if agrees {
                    self.refused_run = 0;
                }
                // The lookups change with the fit: no pair spans the change.
                self.epoch += 1;
            } else if usable {
                self.refused += 1;
                self.refused_run += 1;
                if self.refused_run >= RELEARN_AFTER {
                    self.relearn();
                    return;
                }
            }
        }
        self.sxy = 0.0;
        self.sxx = 0.0;
        self.srr = 0.0;
        self.n = 0;
        self.block_start_ns = t_ns;
    }

    /// The weighted line through the recent blocks, its slope (the drift) drawn towards zero by
    /// what is known of clocks before any data ([`DRIFT_PRIOR`]): a few precise blocks close
    /// together give a slope on a short lever, which must not be carried for seconds as if it
    /// were known, while blocks over a long time find the drift whatever it is. The 1σ is the
    /// offset's at `now_ns`, the slope's uncertainty over the extrapolation included.
    fn fit(&mut self, now_ns: f64) {
        let recent = || self.blocks[..self.len].iter().filter(|b| now_ns - b.t_ns <= WINDOW_NS as f64);
        let (mut sw, mut st, mut sd, mut count) = (0.0, 0.0, 0.0, 0usize);
        for b in recent() {
            sw += b.w;
            st += b.w * b.t_ns;
            sd += b.w * b.delta_ns;
            count += 1;
        }
        if !(sw > 0.0) {
            return;
        }
        let (t_bar, d_bar) = (st / sw, sd / sw);
        let (mut stt, mut std) = (0.0, 0.0);
        for b in recent() {
            stt += b.w * (b.t_ns - t_bar) * (b.t_ns - t_bar);
            std += b.w * (b.t_ns - t_bar) * (b.delta_ns - d_bar);
        }
        // The blocks' own scatter about the line, where it exceeds their stated variances
        // (neighbouring pairs share samples: the stated variances are optimistic); the free
        // slope's line for the scatter, so a drift is not taken for scatter.
        let free = if stt > 0.0 { std / stt } else { 0.0 };
        let fitted = if count >= 3 { 2 } else { 1 };
        let chi2: f64 = recent().map(|b| b.w * (b.delta_ns - d_bar - free * (b.t_ns - t_bar)).powi(2)).sum();
        let scale = if count > fitted { (chi2 / (count - fitted) as f64).max(1.0) } else { 1.0 };
        // The slope with its prior: information stt/scale from the blocks, 1/prior² before.
        let info = stt / scale + 1.0 / (DRIFT_PRIOR * DRIFT_PRIOR);
        let slope = (std / scale / info).clamp(-MAX_DRIFT, MAX_DRIFT);
        // The offset now is bounded; its drift carries it on.
        self.a_ns = (d_bar + slope * (now_ns - t_bar)).clamp(-self.max_ns, self.max_ns) - slope * (now_ns - t_bar);
        self.b = slope;
        self.t_ref_ns = t_bar;
        self.used_blocks = count;
        (self.var0_ns2, self.info) = (scale / sw, info);
        self.sigma_ns = (scale / sw + (now_ns - t_bar).powi(2) / info).sqrt();
        self.in_use |= count >= APPLY_BLOCKS && self.sigma_ns <= APPLY_SIGMA_NS;
    }
}

#[cfg(test)]
mod tests;
