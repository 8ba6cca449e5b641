//! Telemetry of the loop: every cycle's timings, every tracker sample's path and every finished
//! target leave the real-time thread as a `Copy` [`Record`] over a bounded crossbeam channel
//! (`try_send`, drops counted); a normal thread ([`consume`]) records them into HDR histograms
//! (fixed bounds: recording never allocates), prints progress lines, and writes the per-second
//! HdrHistogram interval logs as it goes (one per [`Stage`] with `run --hdr-dir`, the tagged
//! compute / exposure→command log with `run --hdr-log`), which are written atomically at the end.

use crate::control::TargetReport;
use crate::rt_thread::unharden;
pub use crate::stages::histogram;
use crate::stages::{IntervalLog, Stage};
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

/// The percentiles of a histogram of ns values.
pub fn percentiles(h: &Histogram<u64>) -> Percentiles {
    let q = |x: f64| h.value_at_quantile(x) as f64 / 1e3;
    Percentiles { count: h.len(), p50_us: q(0.5), p99_us: q(0.99), p999_us: q(0.999), max_us: h.max() as f64 / 1e3 }
}

#[derive(Debug, Clone, Copy)]
pub(crate) enum Record {
    Cycle {
        compute_ns: u64,
        deadline_ns: u64,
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
    /// One tracker sample taken: exposure → published, published → taken (ns; 0: unknown).
    Sample {
        to_bus_ns: u64,
        to_input_ns: u64,
    },
    Target(TargetReport),
}

pub(crate) struct Telemetry {
    /// Per [`Stage`], indexed by [`Stage::index`].
    pub(crate) stages: Vec<Histogram<u64>>,
    pub(crate) tick: Histogram<u64>,
    pub(crate) inputs: Histogram<u64>,
    pub(crate) send: Histogram<u64>,
    pub(crate) early: Histogram<u64>,
    pub(crate) prepare: Histogram<u64>,
    pub(crate) work: Histogram<u64>,
    pub(crate) age: Histogram<u64>,
    pub(crate) targets: Vec<TargetReport>,
    /// The interval logs asked for: (stage name or `None` for the tagged log, text).
    pub(crate) logs: Vec<(Option<Stage>, Vec<u8>)>,
    /// A log that could not be encoded.
    pub(crate) log_error: Option<String>,
}

impl Telemetry {
    pub(crate) fn empty() -> Self {
        let h = histogram;
        Telemetry {
            stages: Stage::ALL.iter().map(|_| h()).collect(),
            tick: h(),
            inputs: h(),
            send: h(),
            early: h(),
            prepare: h(),
            work: h(),
            age: h(),
            targets: Vec::new(),
            logs: Vec::new(),
            log_error: None,
        }
    }

    /// The histogram of `stage`.
    pub(crate) fn stage(&self, stage: Stage) -> &Histogram<u64> {
        &self.stages[stage.index()]
    }
}

/// Length of one interval of the HdrHistogram interval logs.
const INTERVAL: std::time::Duration = std::time::Duration::from_secs(1);

/// Which interval logs [`consume`] writes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LogRequest {
    /// The run's start (the logs' `StartTime`).
    pub(crate) start: std::time::SystemTime,
    /// The tagged compute / exposure→command log (`run --hdr-log`).
    pub(crate) tagged: bool,
    /// One log per stage (`run --hdr-dir`).
    pub(crate) per_stage: bool,
}

/// The interval logs being written, and the histograms of the current interval.
struct Logs {
    tagged: Option<IntervalLog>,
    per_stage: Vec<IntervalLog>,
    current: Vec<Histogram<u64>>,
    interval_start: std::time::Duration,
    error: Option<String>,
}

impl Logs {
    fn new(req: LogRequest) -> Option<Self> {
        if !req.tagged && !req.per_stage {
            return None;
        }
        let tagged =
            req.tagged.then(|| IntervalLog::new(req.start, "truepose run: controller loop, values in ns", 1000.0));
        let per_stage = if req.per_stage {
            Stage::ALL
                .iter()
                .map(|s| {
                    IntervalLog::new(
                        req.start,
                        &format!("truepose run: {} — {}; values in ns", s.name(), s.describe()),
                        1000.0,
                    )
                })
                .collect()
        } else {
            Vec::new()
        };
        Some(Logs {
            tagged,
            per_stage,
            current: Stage::ALL.iter().map(|_| histogram()).collect(),
            interval_start: std::time::Duration::ZERO,
            error: None,
        })
    }

    /// Closes the interval if `now` is past it.
    fn roll(&mut self, now: std::time::Duration, last: bool) {
        if !last && now - self.interval_start < INTERVAL {
            return;
        }
        // The interval's real length (a stall of the telemetry thread makes it longer than 1 s).
        let length = (now - self.interval_start).max(std::time::Duration::from_millis(1));
        let mut push = |log: &mut IntervalLog, h: &Histogram<u64>, tag| {
            if let Err(e) = log.push(h, self.interval_start, length, tag) {
                self.error.get_or_insert(e.to_string());
            }
        };
        if let Some(t) = self.tagged.as_mut() {
            push(t, &self.current[Stage::Compute.index()], Some("compute"));
            push(t, &self.current[Stage::ExposureToCommand.index()], Some("exposure_to_command"));
        }
        for (log, h) in self.per_stage.iter_mut().zip(&self.current) {
            push(log, h, None);
        }
        for h in &mut self.current {
            h.reset();
        }
        self.interval_start = now;
    }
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
    logs: LogRequest,
    targets_out: Option<crossbeam::channel::Sender<TargetReport>>,
) -> Telemetry {
    unharden(rt_cpu);
    let mut t = Telemetry::empty();
    let mut logs = Logs::new(logs);
    let started = std::time::Instant::now();
    // Records a stage in the run's histogram and the current interval's; `correct`: the expected
    // interval for coordinated-omission correction.
    let record = |t: &mut Telemetry, logs: &mut Option<Logs>, stage: Stage, v: u64, correct: u64| {
        let v = v.max(1);
        let i = stage.index();
        if correct > 0 {
            let _ = t.stages[i].record_correct(v, correct);
        } else {
            t.stages[i].saturating_record(v);
        }
        if let Some(l) = logs.as_mut() {
            if correct > 0 {
                let _ = l.current[i].record_correct(v, correct);
            } else {
                l.current[i].saturating_record(v);
            }
        }
    };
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
        if let Some(l) = logs.as_mut() {
            l.roll(started.elapsed(), false);
        }
        match r {
            Record::Cycle {
                compute_ns,
                deadline_ns,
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
                record(&mut t, &mut logs, Stage::Compute, compute_ns, 0);
                record(&mut t, &mut logs, Stage::DeadlineToCommand, deadline_ns, nominal_period_ns);
                if state_ns > 0 {
                    record(&mut t, &mut logs, Stage::StateToCommand, state_ns, 0);
                }
                if latency_ns > 0 {
                    record(&mut t, &mut logs, Stage::ExposureToCommand, latency_ns, 0);
                }
                if period_ns > 0 {
                    record(&mut t, &mut logs, Stage::PeriodJitter, period_ns.abs_diff(nominal_period_ns), 0);
                }
                t.tick.saturating_record(tick_ns.max(1));
                t.inputs.saturating_record(inputs_ns.max(1));
                t.send.saturating_record(send_ns.max(1));
                if early_ns > 0 {
                    t.early.saturating_record(early_ns);
                }
                t.prepare.saturating_record(prepare_ns.max(1));
                t.work.saturating_record(work_ns.max(1));
                if age_ns > 0 {
                    t.age.saturating_record(age_ns);
                }
            }
            Record::Sample { to_bus_ns, to_input_ns } => {
                if to_bus_ns > 0 {
                    record(&mut t, &mut logs, Stage::ExposureToBus, to_bus_ns, 0);
                }
                if to_input_ns > 0 {
                    record(&mut t, &mut logs, Stage::BusToInput, to_input_ns, 0);
                }
                if to_bus_ns > 0 && to_input_ns > 0 {
                    record(&mut t, &mut logs, Stage::ExposureToInput, to_bus_ns + to_input_ns, 0);
                }
            }
            Record::Target(r) => {
                if let Some(total) = progress {
                    eprintln!("{}", progress_line(&r, total));
                }
                if let Some(out) = &targets_out {
                    let _ = out.try_send(r);
                }
                t.targets.push(r);
            }
        }
    }
    if let Some(mut l) = logs {
        l.roll(started.elapsed(), true);
        t.log_error = l.error.take();
        if let Some(tagged) = l.tagged {
            t.logs.push((None, tagged.into_bytes()));
        }
        for (s, log) in Stage::ALL.iter().zip(l.per_stage) {
            t.logs.push((Some(*s), log.into_bytes()));
        }
    }
    t
}
