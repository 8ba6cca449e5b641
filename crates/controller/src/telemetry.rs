//! Telemetry of the loop: every cycle's timings and every finished target leave the real-time
//! thread as a `Copy` [`Record`] over a bounded crossbeam channel (`try_send`, drops counted); a
//! normal thread ([`consume`]) records them into HDR histograms (fixed bounds: recording never
//! allocates), prints progress lines, and keeps per-second interval histograms for the
//! HdrHistogram interval log, which is written atomically at the end.

use crate::control::TargetReport;
use crate::rt_thread::unharden;
use crossbeam::channel::Receiver;
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Percentiles of one histogram (µs).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, Default)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// p50 (µs).
    pub p50_us: f64,
    /// p99 (µs).
    pub p99_us: f64,
    /// p99.9 (µs).
    pub p999_us: f64,
    /// max (µs).
    pub max_us: f64,
}

pub(crate) fn percentiles(h: &Histogram<u64>) -> Percentiles {
    let q = |x: f64| h.value_at_quantile(x) as f64 / 1e3;
    Percentiles { count: h.len(), p50_us: q(0.5), p99_us: q(0.99), p999_us: q(0.999), max_us: h.max() as f64 / 1e3 }
}

#[derive(Debug, Clone, Copy)]
pub(crate) enum Record {
    Cycle {
        compute_ns: u64,
        tick_ns: u64,
        inputs_ns: u64,
        send_ns: u64,
        early_ns: u64,
        prepare_ns: u64,
        work_ns: u64,
        period_ns: u64,
        age_ns: u64,
        latency_ns: u64,
        state_ns: u64,
    },
    Target(TargetReport),
}

/// A histogram for 1 ns … 60 s at 3 significant digits (fixed bounds: recording never allocates).
pub(crate) fn histogram() -> Histogram<u64> {
    Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)
        .unwrap_or_else(|_| Histogram::new(3).unwrap_or_else(|_| unreachable!("3 significant digits are valid")))
}

pub(crate) struct Telemetry {
    pub(crate) compute: Histogram<u64>,
    pub(crate) tick: Histogram<u64>,
    pub(crate) inputs: Histogram<u64>,
    pub(crate) send: Histogram<u64>,
    pub(crate) early: Histogram<u64>,
    pub(crate) prepare: Histogram<u64>,
    pub(crate) work: Histogram<u64>,
    pub(crate) jitter: Histogram<u64>,
    pub(crate) age: Histogram<u64>,
    pub(crate) latency: Histogram<u64>,
    pub(crate) state: Histogram<u64>,
    pub(crate) targets: Vec<TargetReport>,
    /// Per-second interval histograms (offset from the start, compute, exposure→command).
    pub(crate) intervals: Vec<(std::time::Duration, Histogram<u64>, Histogram<u64>)>,
}

impl Telemetry {
    pub(crate) fn empty() -> Self {
        let h = histogram;
        Telemetry {
            compute: h(),
            tick: h(),
            inputs: h(),
            send: h(),
            early: h(),
            prepare: h(),
            work: h(),
            jitter: h(),
            age: h(),
            latency: h(),
            state: h(),
            targets: Vec::new(),
            intervals: Vec::new(),
        }
    }
}

/// Length of one interval of the HdrHistogram interval log.
const INTERVAL: std::time::Duration = std::time::Duration::from_secs(1);

/// Writes the interval log (one compute and one exposure→command histogram per interval, tagged).
pub(crate) fn write_interval_log(
    path: &std::path::Path,
    start: std::time::SystemTime,
    t: &Telemetry,
) -> std::io::Result<()> {
    use hdrhistogram::serialization::V2DeflateSerializer;
    use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
    let mut buf = Vec::new();
    let mut ser = V2DeflateSerializer::new();
    {
        let mut w = IntervalLogWriterBuilder::new()
            .add_comment("truepose run: controller loop, values in ns")
            .with_start_time(start)
            .with_max_value_divisor(1000.0)
            .begin_log_with(&mut buf, &mut ser)
            .map_err(std::io::Error::other)?;
        for (offset, compute, latency) in &t.intervals {
            for (h, tag) in [(compute, "compute"), (latency, "exposure_to_command")] {
                let tag = Tag::new(tag);
                w.write_histogram(h, *offset, INTERVAL, tag).map_err(|e| std::io::Error::other(format!("{e:?}")))?;
            }
        }
    }
    truepose_io::write_atomic(path, &buf)
}

fn progress_line(r: &TargetReport, total: Option<usize>) -> String {
    let total = total.map_or("?".to_owned(), |t| t.to_string());
    let err = match (r.error_mm, r.error_deg) {
        (Some(p), Some(d)) => format!("error {p:.3} mm {d:.4}°"),
        _ => "no measurement".to_owned(),
    };
    let c = r.correction_mm;
    let how = if r.converged {
        "converged"
    } else if r.frozen {
        "feedback frozen"
    } else {
        "not converged"
    };
    format!(
        "truepose run: target {}/{total}: {how}, {} rounds, {err}, correction [{:.3}, {:.3}, {:.3}] mm",
        r.index + 1,
        r.rounds,
        c[0],
        c[1],
        c[2]
    )
}

pub(crate) fn consume(
    rx: Receiver<Record>,
    nominal_period_ns: u64,
    progress: Option<Option<usize>>,
    rt_cpu: Option<usize>,
) -> Telemetry {
    unharden(rt_cpu);
    let h = histogram;
    let mut t = Telemetry::empty();
    let started = std::time::Instant::now();
    let (mut ic, mut il, mut interval_start) = (h(), h(), std::time::Duration::ZERO);
    // Poll rather than block: a blocked receiver makes every `try_send` of the real-time thread
    // a futex wake-up (a syscall in the loop); polling every 5 ms keeps the sender syscall-free.
    loop {
        let r = match rx.try_recv() {
            Ok(r) => r,
            Err(crossbeam::channel::TryRecvError::Empty) => {
                std::thread::sleep(std::time::Duration::from_millis(5));
                continue;
            }
            Err(crossbeam::channel::TryRecvError::Disconnected) => break,
        };
        match r {
            Record::Cycle {
                compute_ns,
                tick_ns,
                inputs_ns,
                send_ns,
                early_ns,
                prepare_ns,
                work_ns,
                period_ns,
                age_ns,
                latency_ns,
                state_ns,
            } => {
                if state_ns > 0 {
                    t.state.saturating_record(state_ns);
                }
                let now = started.elapsed();
                if now - interval_start >= INTERVAL {
                    t.intervals.push((
                        interval_start,
                        std::mem::replace(&mut ic, h()),
                        std::mem::replace(&mut il, h()),
                    ));
                    interval_start = now;
                }
                ic.saturating_record(compute_ns.max(1));
                if latency_ns > 0 {
                    il.saturating_record(latency_ns);
                }
                t.compute.saturating_record(compute_ns.max(1));
                t.tick.saturating_record(tick_ns.max(1));
                t.inputs.saturating_record(inputs_ns.max(1));
                t.send.saturating_record(send_ns.max(1));
                if early_ns > 0 {
                    t.early.saturating_record(early_ns);
                }
                t.prepare.saturating_record(prepare_ns.max(1));
                t.work.saturating_record(work_ns.max(1));
                if period_ns > 0 {
                    t.jitter.saturating_record(period_ns.abs_diff(nominal_period_ns).max(1));
                }
                if age_ns > 0 {
                    t.age.saturating_record(age_ns);
                }
                if latency_ns > 0 {
                    t.latency.saturating_record(latency_ns);
                }
            }
            Record::Target(r) => {
                if let Some(total) = progress {
                    eprintln!("{}", progress_line(&r, total));
                }
                t.targets.push(r);
            }
        }
    }
    t.intervals.push((interval_start, ic, il));
    t
}
