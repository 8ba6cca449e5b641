//! The safety envelope's cost per loop cycle: what the validators and the command guard add to a
//! 500 Hz cycle with a 1 kHz tracker (two tracker samples, one joint state, one command), against
//! the same cycle's bookkeeping without them, in the same run.
//!
//! Each sample is the mean over a batch of 64 cycles (one cycle is shorter than the clock's
//! overhead), recorded in picoseconds; five rounds, because this shared VM's host noise moves p50
//! between rounds.
//! Run: `cargo run --release -p truepose-bench --bin guard`

#![allow(clippy::expect_used)]

use nalgebra::SVector;
use std::hint::black_box;
use std::time::Instant;
use truepose_bench::{histogram, machine, percentiles};
use truepose_bus::{TrackerSample, validate};
use truepose_controller::CommandGuard;

const BATCH: usize = 64;

/// One cycle's inputs: the joint state (and command) and two tracker samples.
type Cycle = (SVector<f64, 6>, TrackerSample, TrackerSample);
const SAMPLES: usize = 20_000;

fn main() {
    let limits = [(-2.0 * std::f64::consts::PI, 2.0 * std::f64::consts::PI); 6];
    let guard = CommandGuard {
        limits_rad: limits,
        max_speed_rad_s: 2.0,
        period_ns: 2_000_000,
        max_state_age_ns: 100_000_000,
        max_lead_rad: 0.5,
    };
    let q0 = SVector::<f64, 6>::from([0.2, -1.3, 1.5, -1.8, -1.57, 0.0]);
    let cycles: Vec<Cycle> = (0..BATCH * 16)
        .map(|i| {
            let q = q0 + SVector::repeat(1e-4 * (i % 32) as f64);
            let s = |k: u64| TrackerSample {
                seq: 2 * i as u64 + k,
                exposure_ns: 1_000_000_000 + (2 * i as u64 + k) * 1_000_000,
                publish_ns: 0,
                position_mm: [2000.0 + i as f64 * 1e-3, 1500.0, 400.0],
                quaternion: [0.5, 0.5, 0.5, 0.5],
                valid: 1,
                reserved: 0,
            };
            (q, s(0), s(1))
        })
        .collect();
    println!(
        "truepose bench guard — {} — per 500 Hz cycle: 2 tracker samples + 1 joint state validated, 1 command guarded; batches of {BATCH}",
        machine()
    );
    let run = |name: &str, f: &mut dyn FnMut(usize, &Cycle) -> u64| {
        let mut h = histogram();
        let mut acc = 0u64;
        for s in 0..SAMPLES + 1000 {
            let base = (s % 16) * BATCH;
            let t = Instant::now();
            for (i, c) in cycles[base..base + BATCH].iter().enumerate() {
                acc = acc.wrapping_add(f(base + i, black_box(c)));
            }
            let ps = t.elapsed().as_nanos() as u64 * 1000 / BATCH as u64;
            if s >= 1000 {
                h.saturating_record(ps.max(1));
            }
        }
        black_box(acc);
        println!("  {name:<40} {}", percentiles(&h, 1000.0, "ns"));
        h.value_at_quantile(0.5)
    };
    for round in 1..=5 {
        println!("round {round}");
        // The baseline: the same data touched, nothing checked.
        let base = run("baseline (no checks)", &mut |i, (q, a, b)| {
            (q[0].to_bits() ^ a.exposure_ns ^ b.exposure_ns ^ i as u64) & 1
        });
        let mut last = (0u64, q0);
        let checked = run("validators + command guard", &mut |i, (q, a, b)| {
            let now = a.exposure_ns + 3_000_000;
            let mut ok = 0u64;
            ok += u64::from(validate::tracker_sample(a, now, a.exposure_ns - 1, 100_000_000, 0).is_ok());
            ok += u64::from(validate::tracker_sample(b, now, a.exposure_ns, 100_000_000, 0).is_ok());
            ok += u64::from(validate::joint_state(&(*q).into(), &[0.0; 6], &limits).is_ok());
            let t = 1_000_000_000 + i as u64 * 2_000_000;
            ok += u64::from(guard.check(q, t, Some((t - 2_000_000, last.1)), Some((t, *q))).is_ok());
            last = (t, *q);
            ok
        });
        println!("  added per cycle: p50 {:.3} ns", (checked as f64 - base as f64) / 1000.0);
    }
}
