//! The clock estimator against synthetic motion with a known offset.

use super::*;

/// A marker moving back and forth along x (100 mm/s · sin(2π t / 0.6 s): the velocity
/// changing all the time) seen at 100 Hz with 0.02 mm noise by a tracker whose clock is
/// `offset(t)` ahead (ns, t in s since the start); a sample arrives `arrival(t)` after its
/// exposure (ns).
struct Motion {
    t0: u64,
    t: u64,
    rng: u64,
    /// Scale of the motion (1: 100 mm/s).
    amp: f64,
}

impl Motion {
    fn new() -> Self {
        Motion { t0: 1_000_000_000, t: 1_000_000_000, rng: 12345, amp: 1.0 }
    }

    fn noise(&mut self) -> f64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        (self.rng as f64 / u64::MAX as f64 - 0.5) * 0.07 // ±0.035: σ ≈ 0.02 mm
    }

    /// Runs `seconds` more.
    fn run(
        &mut self,
        est: &mut ClockEstimator,
        seconds: f64,
        offset: impl Fn(f64) -> f64,
        mut arrival: impl FnMut(&mut Self) -> f64,
    ) {
        let amp = self.amp;
        let x = move |t: f64| -amp * 100.0 * 0.6 / std::f64::consts::TAU * (std::f64::consts::TAU * t / 0.6).cos();
        let vx = move |t: f64| amp * 100.0 * (std::f64::consts::TAU * t / 0.6).sin();
        let end = self.t + (seconds * 1e9) as u64;
        while self.t < end {
            self.t += 10_000_000;
            let t0 = self.t0;
            let ts = move |u: u64| (u as f64 - t0 as f64) * 1e-9;
            let stamp = (self.t as f64 + offset(ts(self.t))) as u64;
            let arrived = self.t + arrival(self) as u64;
            est.arrived(stamp, arrived);
            let looked = est.robot_time(stamp);
            // Measured at the true time; predicted at the looked-up one.
            let (nx, ny, nz) = (self.noise(), self.noise(), self.noise());
            let r = Vector3::new(x(ts(self.t)) - x(ts(looked)) + nx, ny, nz);
            let v = Vector3::new(vx(ts(looked)), 0.0, 0.0);
            est.observe(looked, r, v, [0.0; 6]);
        }
    }

    fn elapsed_s(&self) -> f64 {
        (self.t - self.t0) as f64 * 1e-9
    }
}

/// A clock 2 ms ahead and 50 ppm fast, samples arriving 3 ms after their exposure: the
/// estimate comes within 0.1 ms of the true offset and finds the drift.
#[test]
fn offset_and_drift_are_found_from_the_motion() {
    let offset = |t: f64| 2e6 + 50e-6 * t * 1e9;
    let mut est = ClockEstimator::new(0.0, 50e6);
    let mut m = Motion::new();
    m.run(&mut est, 40.0, offset, |_| 3e6);
    let (truth, got) = (offset(m.elapsed_s()), est.offset_ns(m.t));
    assert!((got - truth).abs() < 0.1e6, "offset {got} ns, true {truth} ns");
    assert!((est.drift_ppm() - 50.0).abs() < 10.0, "drift {} ppm", est.drift_ppm());
    assert!(est.blocks() >= 30);
    assert_eq!(est.restarts(), 0);
}

/// A tracker 8 ms ahead, its samples arriving 3 … 23 ms after their exposure (a loaded
/// machine): the arrivals' bound steps up as the quicker ones come, each step moving the
/// lookups (a block measured against two lookups is dropped); the estimate is still found.
#[test]
fn a_bound_that_creeps_up_under_load_does_not_mislead() {
    let offset = |_: f64| 8e6;
    let mut est = ClockEstimator::new(0.0, 50e6);
    let mut m = Motion::new();
    // Mostly 23 ms late; now and then (one in 200) one that came sooner.
    m.run(&mut est, 30.0, offset, |m| {
        let u = m.noise() / 0.07 + 0.5;
        3e6 + if u < 0.005 { 20e6 * u / 0.005 } else { 20e6 }
    });
    let got = est.offset_ns(m.t);
    assert!(est.applied() && (got - 8e6).abs() < 0.1e6, "offset {got} ns, true 8 ms");
}

/// A tracker whose clock jumps (restarted) after its offset was learnt — forward by 8 ms (the
/// arrivals prove the estimate wrong at once) or back by 8 ms (the motion's blocks are refused
/// until [`RELEARN_AFTER`] in a row): the estimate is dropped and the new offset learnt; it
/// does not hold the old one for the rest of the run.
#[test]
fn a_clock_that_jumps_is_learnt_again() {
    for jump in [8e6, -8e6] {
        let offset = move |t: f64| 1e6 + if t > 20.0 { jump } else { 0.0 };
        let mut est = ClockEstimator::new(0.0, 50e6);
        let mut m = Motion::new();
        m.run(&mut est, 20.0, offset, |_| 3e6);
        assert!(est.applied() && (est.offset_ns(m.t) - 1e6).abs() < 0.1e6, "{}", est.offset_ns(m.t));
        // Forward: the first arrival after the jump proves it (the blocks would take 5 s).
        m.run(&mut est, 1.0, offset, |_| 3e6);
        assert_eq!(est.restarts(), usize::from(jump > 0.0), "jump {jump}");
        m.run(&mut est, 24.0, offset, |_| 3e6);
        let got = est.offset_ns(m.t);
        assert!(est.restarts() >= 1, "jump {jump}: not learnt again");
        assert!(est.applied() && (got - 1e6 - jump).abs() < 0.1e6, "jump {jump}: offset {got} ns");
    }
}

/// A few seconds of brisk motion (precise blocks, whose apparent offset creeps by 40 µs a
/// second: the arm's lag behind its encoders changing) and then a slow one (vague blocks:
/// path mode on a straight line): the drift is not taken from the precise blocks' short
/// lever and carried over the slow part (it was: 0.8 ms off), and the 1σ is honest.
#[test]
fn precise_blocks_close_together_give_no_drift() {
    let offset = |t: f64| 1e6 + if t < 3.5 { 40e3 * t } else { 0.0 };
    let mut est = ClockEstimator::new(0.0, 50e6);
    let mut m = Motion::new();
    m.run(&mut est, 3.5, offset, |_| 3e6);
    m.amp = 0.1;
    m.run(&mut est, 20.0, offset, |_| 3e6);
    let (got, sigma) = (est.offset_ns(m.t), est.sigma_ns());
    assert!(est.applied() && (got - 1e6).abs() < 0.2e6, "offset {got} ns ± {sigma}, drift {} ppm", est.drift_ppm());
    assert!((got - 1e6).abs() <= 3.0 * sigma, "offset {got} ns ± {sigma}: the 1σ claims too much");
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
