//! The mechanical loop delay: small steps of joint 1 (a rotation about the vertical base axis, the
//! marker moving sideways by `step_mm`), commanded while the robot is idle, timed from the
//! command to the joints the robot reports moving (the servo delay) and from that motion to the
//! tracker samples that show it (the tracker delay), and from the command to the first sample
//! beyond a threshold above the tracker's noise (what a controller can see at the earliest).
//!
//! The servo delay of each step is where the first reported joint motion extrapolates back to
//! zero; the tracker delay is the time shift that best lays the tracker's displacement along the
//! step over the displacement the reported joints give (least squares over every step, on the
//! samples' bus stamps), so neither depends on a threshold.

use anyhow::{Result, bail};
use nalgebra::{SVector, Vector3};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use truepose_bus::{Subscriber, TrackerSample, now_ns, validate};
use truepose_controller::RobotLink;
use truepose_model::Kinematics;

/// The step test's settings.
#[derive(Debug, Clone, Copy)]
pub struct StepOptions {
    /// Marker displacement of a step (mm).
    pub step_mm: f64,
    /// Steps (out and back alternately).
    pub steps: usize,
    /// Time held after each step (s).
    pub hold_s: f64,
}

/// Mean, spread and range of one figure over the steps (ms).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Spread {
    /// Mean (ms).
    pub mean_ms: f64,
    /// Standard deviation (ms).
    pub sd_ms: f64,
    /// Smallest (ms).
    pub min_ms: f64,
    /// Largest (ms).
    pub max_ms: f64,
}

impl Spread {
    fn of(v: &[f64]) -> Option<Self> {
        if v.is_empty() {
            return None;
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
        let (min, max) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(*x), b.max(*x)));
        Some(Spread { mean_ms: mean, sd_ms: sd, min_ms: min, max_ms: max })
    }
}

/// What the step test found.
#[derive(Debug, Clone, Serialize)]
pub struct StepResult {
    /// Steps made.
    pub steps: usize,
    /// Marker displacement per step (mm).
    pub step_mm: f64,
    /// Joint 1 rotation per step (deg).
    pub joint1_step_deg: f64,
    /// Command → the reported joints start moving (ms): the servo's dead time, with the wait for
    /// the robot's next cycle.
    pub servo_delay: Spread,
    /// Steps whose motion started before the first reported state after the command: their
    /// servo delay is 0 within the state period's resolution.
    pub servo_delay_below_resolution: usize,
    /// Motion start → 63 % of the step in the reported joints (ms): the servo's time constant.
    pub servo_time_constant: Spread,
    /// Motion (the reported joints) → tracker samples showing it on the bus (ms), fitted over
    /// every step.
    pub tracker_delay_ms: f64,
    /// The same fit against the samples' exposure stamps (ms): 0 when the tracker stamps its
    /// exposures on this machine's clock truthfully; a clock offset or a stamp error otherwise.
    pub exposure_stamp_offset_ms: f64,
    /// Command → the first sample on the bus beyond the threshold (ms, a 5-sample trailing mean).
    pub command_to_tracker: Spread,
    /// The threshold (mm along the step).
    pub threshold_mm: f64,
    /// The tracker's noise along the step while idle, 1σ per sample (mm).
    pub tracker_noise_mm: f64,
    /// The robot's state period (ms).
    pub state_period_ms: f64,
    /// Tracker samples used.
    pub samples: usize,
    /// The mean response: (ms since the command, joints' displacement, tracker's displacement,
    /// both as a share of the step).
    #[serde(skip)]
    pub response: Vec<(f64, f64, f64)>,
}

struct Step {
    sent_ns: u64,
    sign: f64,
}

/// Runs the test: the robot must be idle (it is refused otherwise). `model` maps joints to the
/// marker (any reasonable model: only displacements of a fraction of a millimetre are used).
pub fn run(
    link: &mut truepose_controller::Guarded<'_>,
    tracker: &Subscriber<TrackerSample>,
    model: &Kinematics<6>,
    period_ns: u64,
    opts: StepOptions,
    stop: &AtomicBool,
) -> Result<StepResult> {
    if !(0.1..=0.5).contains(&opts.step_mm) {
        bail!("--step-mm {}: 0.1 … 0.5 mm", opts.step_mm);
    }
    let mut states: Vec<(u64, SVector<f64, 6>)> = Vec::new();
    let mut samples: Vec<(u64, u64, Vector3<f64>)> = Vec::new();
    let limits = *model.limits();
    let mut collect = |link: &mut dyn RobotLink, states: &mut Vec<(u64, SVector<f64, 6>)>| -> Result<()> {
        link.poll(&mut |t, q, qd| {
            if validate::joint_state(&q.into(), &qd.into(), &limits).is_ok() {
                states.push((t, q));
            }
        })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut last = samples.last().map_or(0, |s| s.1);
        while let Some(s) = tracker.try_recv()? {
            if validate::tracker_sample(&s, now_ns(), last, 100_000_000, 0).is_ok() {
                last = s.exposure_ns;
                samples.push((s.publish_ns, s.exposure_ns, Vector3::from(s.position_mm)));
            }
        }
        Ok(())
    };
    // Wait for the robot, then hold where it is for half a second: the baseline.
    let link: &mut truepose_controller::Guarded<'_> = link;
    let t0 = now_ns();
    while states.is_empty() {
        wait(link, period_ns);
        collect(link, &mut states)?;
        if now_ns() - t0 > 5_000_000_000 {
            bail!("step test: no joint state from the robot in 5 s");
        }
    }
    let q0 = states[states.len() - 1].1;
    let mut cmd = q0;
    let mut steps: Vec<Step> = Vec::new();
    let hold_ns = (opts.hold_s * 1e9) as u64;
    let baseline_ns = 500_000_000u64;
    // The joint-1 rotation that moves the marker by step_mm.
    let p = |q: &SVector<f64, 6>| model.tracker_from_marker(q).translation.vector;
    let probe = 1e-4;
    let mut qp = q0;
    qp[0] += probe;
    let per_rad = (p(&qp) - p(&q0)).norm() / probe;
    if !(per_rad > 10.0) {
        bail!("step test: the marker is {per_rad:.1} mm/rad from joint 1's axis: too close for a step along it");
    }
    let dq = opts.step_mm / per_rad;
    let mut q_step = q0;
    q_step[0] += dq;
    let axis = (p(&q_step) - p(&q0)).normalize();
    let start = now_ns();
    let total = baseline_ns + opts.steps as u64 * hold_ns;
    let mut next_send = start;
    loop {
        if stop.load(Ordering::Relaxed) {
            let _ = link.hold();
            bail!("step test: stopped");
        }
        wait(link, period_ns);
        collect(link, &mut states)?;
        let now = now_ns();
        let elapsed = now - start;
        if elapsed >= total {
            break;
        }
        let k = (elapsed.saturating_sub(baseline_ns) / hold_ns) as usize;
        if elapsed >= baseline_ns && k >= steps.len() {
            if steps.is_empty() {
                idle_check(&states, start)?;
            }
            let out = k.is_multiple_of(2);
            cmd = if out { q_step } else { q0 };
            link.send(&cmd).map_err(|e| anyhow::anyhow!("step test: {e}"))?;
            steps.push(Step { sent_ns: now_ns(), sign: if out { 1.0 } else { -1.0 } });
            next_send = now + period_ns;
        } else if link.paces() || now >= next_send {
            link.send(&cmd).map_err(|e| anyhow::anyhow!("step test: {e}"))?;
            next_send += period_ns;
        }
    }
    let _ = link.hold();
    analyse(&states, &samples, &steps, &|q| p(q).dot(&axis), &|x| x.dot(&axis), opts, dq, start + baseline_ns)
}

fn wait(link: &mut dyn RobotLink, period_ns: u64) {
    if link.paces() {
        link.wait_state(2 * period_ns);
    } else {
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
}

/// Refuses a robot that moves in the baseline.
fn idle_check(states: &[(u64, SVector<f64, 6>)], from: u64) -> Result<()> {
    let q: Vec<&SVector<f64, 6>> = states.iter().filter(|s| s.0 >= from).map(|s| &s.1).collect();
    let Some(first) = q.first() else { bail!("step test: no joint state in the baseline") };
    let spread = q.iter().map(|x| (*x - *first).amax()).fold(0.0, f64::max);
    if !(spread <= 1e-4) {
        bail!(
            "step test: the robot moved {:.4}° in the half second before the steps: it must be idle",
            spread.to_degrees()
        );
    }
    Ok(())
}

/// The displacement along the step at `t` from a time series (linear between points).
fn at(series: &[(f64, f64)], t: f64) -> Option<f64> {
    let j = series.partition_point(|p| p.0 < t);
    if j == 0 || j >= series.len() {
        return None;
    }
    let (a, b) = (series[j - 1], series[j]);
    let w = (t - a.0) / (b.0 - a.0).max(1e-9);
    Some(a.1 + (b.1 - a.1) * w)
}

#[allow(clippy::too_many_arguments)]
fn analyse(
    states: &[(u64, SVector<f64, 6>)],
    samples: &[(u64, u64, Vector3<f64>)],
    steps: &[Step],
    joint_disp: &dyn Fn(&SVector<f64, 6>) -> f64,
    sample_disp: &dyn Fn(&Vector3<f64>) -> f64,
    opts: StepOptions,
    dq: f64,
    first_step_ns: u64,
) -> Result<StepResult> {
    if steps.len() < 2 {
        bail!("step test: {} steps made", steps.len());
    }
    let ms = |t: u64| t as f64 * 1e-6;
    // Time in ms from the first step; displacement along the step in mm.
    let origin = first_step_ns.saturating_sub(1_000_000_000);
    let rel = |t: u64| ms(t.saturating_sub(origin));
    let joints: Vec<(f64, f64)> = states.iter().map(|(t, q)| (rel(*t), joint_disp(q))).collect();
    let bus: Vec<(f64, f64)> = samples.iter().map(|s| (rel(s.0), sample_disp(&s.2))).collect();
    let exposed: Vec<(f64, f64)> = samples.iter().map(|s| (rel(s.1), sample_disp(&s.2))).collect();
    let state_period_ms = if joints.len() > 1 {
        (joints[joints.len() - 1].0 - joints[0].0) / (joints.len() - 1) as f64
    } else {
        f64::NAN
    };
    let hold_ms = opts.hold_s * 1e3;
    let mean_before = |s: &[(f64, f64)], c: f64, span: f64| {
        let v: Vec<f64> = s.iter().filter(|p| p.0 > c - span && p.0 <= c).map(|p| p.1).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    // Tracker noise along the step in the baseline (the last 400 ms before the first step).
    let c0 = rel(steps[0].sent_ns);
    let base: Vec<f64> = bus.iter().filter(|p| p.0 > c0 - 400.0 && p.0 <= c0).map(|p| p.1).collect();
    if base.len() < 20 {
        bail!(
            "step test: {} tracker samples in the 400 ms before the first step (is the tracker publishing? samples older than 100 ms are refused as stale)",
            base.len()
        );
    }
    let bm = base.iter().sum::<f64>() / base.len() as f64;
    let noise = (base.iter().map(|x| (x - bm).powi(2)).sum::<f64>() / (base.len() - 1) as f64).sqrt();
    let threshold = 0.5 * opts.step_mm;
    if !(4.0 * noise / 5f64.sqrt() < threshold) {
        bail!(
            "step test: a {:.2} mm step is within the tracker's noise ({noise:.3} mm 1σ along it): raise --step-mm (up to 0.5)",
            opts.step_mm
        );
    }
    let (mut servo, mut tau, mut seen) = (Vec::new(), Vec::new(), Vec::new());
    let mut at_command = 0usize;
    let mut windows = Vec::new();
    for s in steps {
        let c = rel(s.sent_ns);
        let (Some(jb), Some(tb)) = (mean_before(&joints, c, 20.0), mean_before(&bus, c, 100.0)) else { continue };
        let a = opts.step_mm;
        // Share of the step reached, per reported joint state after the command.
        let moving: Vec<(f64, f64)> =
            joints.iter().filter(|p| p.0 > c && p.0 <= c + hold_ms).map(|p| (p.0, s.sign * (p.1 - jb) / a)).collect();
        let Some(i1) = moving.iter().position(|p| p.1 > 0.02) else { continue };
        let onset = match (i1.checked_sub(1).map(|i| moving[i].0), moving.get(i1), moving.get(i1 + 1)) {
            (prev, Some(&(t1, x1)), Some(&(t2, x2))) if x2 > x1 => {
                let t = t1 - x1 * (t2 - t1) / (x2 - x1);
                t.max(prev.unwrap_or(c)).min(t1)
            }
            (_, Some(&(t1, _)), _) => t1,
            _ => continue,
        };
        if onset <= c {
            at_command += 1; // moving at the first state after the command: below its resolution
        }
        servo.push(onset - c);
        if let Some(j) = moving.iter().position(|p| p.1 >= 0.632) {
            let t63 = if j > 0 {
                let (a0, b0) = (moving[j - 1], moving[j]);
                a0.0 + (0.632 - a0.1) / (b0.1 - a0.1).max(1e-9) * (b0.0 - a0.0)
            } else {
                moving[j].0
            };
            tau.push(t63 - onset);
        }
        // The first bus sample whose 5-sample trailing mean is beyond the threshold.
        let after: Vec<&(f64, f64)> = bus.iter().filter(|p| p.0 > c - 5.0 && p.0 <= c + hold_ms).collect();
        for w in after.windows(5) {
            let m = w.iter().map(|p| s.sign * (p.1 - tb)).sum::<f64>() / 5.0;
            if w[4].0 > c && m >= threshold {
                seen.push(w[4].0 - c);
                break;
            }
        }
        windows.push((c, s.sign, jb, tb));
    }
    if servo.len() < steps.len() / 2 + 1 {
        bail!(
            "step test: the reported joints moved in {} of {} steps within the {hold_ms:.0} ms hold (a servo dead time longer than that? raise --step-hold-ms)",
            servo.len(),
            steps.len()
        );
    }
    // Tracker delay: the shift δ minimising Σ (tracker(t) − joints(t − δ))² over every step.
    let cost = |series: &[(f64, f64)], d: f64| -> (f64, usize) {
        let (mut sse, mut n) = (0.0, 0usize);
        for &(c, sign, jb, tb) in &windows {
            for p in series.iter().filter(|p| p.0 > c - 20.0 && p.0 <= c + hold_ms) {
                if let Some(j) = at(&joints, p.0 - d) {
                    sse += (sign * (p.1 - tb) - sign * (j - jb)).powi(2);
                    n += 1;
                }
            }
        }
        (if n == 0 { f64::INFINITY } else { sse / n as f64 }, n)
    };
    // The best (cost, shift) on a grid from `lo` to `hi` in steps of `by`, starting from `best`.
    let scan = |series: &[(f64, f64)], mut best: (f64, f64), lo: f64, hi: f64, by: f64| {
        let mut d = lo;
        while d <= hi {
            let (c, _) = cost(series, d);
            if c < best.0 {
                best = (c, d);
            }
            d += by;
        }
        best
    };
    let fit = |series: &[(f64, f64)], lo: f64, hi: f64| -> f64 {
        let coarse = scan(series, (f64::INFINITY, 0.0), lo, hi, 0.5);
        let best = scan(series, coarse, coarse.1 - 0.5, coarse.1 + 0.5, 0.02);
        // Nothing matched, or the best shift at the edge of the range: no estimate.
        if !best.0.is_finite() || (lo > 0.0 && best.1 <= lo + 0.5) || best.1 >= hi - 0.5 { f64::NAN } else { best.1 }
    };
    let max_shift = (hold_ms / 2.0).min(200.0);
    let tracker_delay_ms = fit(&bus, 0.0, max_shift);
    if !tracker_delay_ms.is_finite() {
        bail!(
            "step test: no tracker delay below {max_shift:.0} ms fits the samples (half the --step-hold-ms, at most 200 ms; samples older than 100 ms are refused as stale)"
        );
    }
    let exposure_stamp_offset_ms = fit(&exposed, -max_shift, max_shift);
    // The mean response, for the figure: 1 ms bins from −10 ms to the hold.
    let mut response = Vec::new();
    let mut t = -10.0;
    while t < hold_ms.min(150.0) {
        let (mut sj, mut st, mut n) = (0.0, 0.0, 0usize);
        for &(c, sign, jb, tb) in &windows {
            let tv: Vec<f64> =
                bus.iter().filter(|p| p.0 >= c + t && p.0 < c + t + 1.0).map(|p| sign * (p.1 - tb)).collect();
            if let (Some(j), false) = (at(&joints, c + t + 0.5), tv.is_empty()) {
                sj += sign * (j - jb);
                st += tv.iter().sum::<f64>() / tv.len() as f64;
                n += 1;
            }
        }
        if n > 0 {
            response.push((t + 0.5, sj / n as f64 / opts.step_mm, st / n as f64 / opts.step_mm));
        }
        t += 1.0;
    }
    let none = Spread { mean_ms: f64::NAN, sd_ms: f64::NAN, min_ms: f64::NAN, max_ms: f64::NAN };
    Ok(StepResult {
        steps: steps.len(),
        step_mm: opts.step_mm,
        joint1_step_deg: dq.to_degrees(),
        servo_delay: Spread::of(&servo).unwrap_or(none),
        servo_delay_below_resolution: at_command,
        servo_time_constant: Spread::of(&tau).unwrap_or(none),
        tracker_delay_ms,
        exposure_stamp_offset_ms,
        command_to_tracker: Spread::of(&seen).unwrap_or(none),
        threshold_mm: threshold,
        tracker_noise_mm: noise,
        state_period_ms,
        samples: cost(&bus, tracker_delay_ms).1,
        response,
    })
}
