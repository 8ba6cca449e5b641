//! The results of `truepose latency` as files: `latency.json` (one document, units in the keys),
//! one percentile-distribution plot per stage with every configuration overlaid (PNG and SVG, the
//! plot HdrHistogram users know: latency against percentile on a log scale up to 99.999 %), the
//! step response, and `index.html` with the machine's description.

use super::{Summary, read_stage_logs};
use anyhow::Result;
use std::fmt::Write as _;
use std::path::Path;
use truepose_controller::Stage;
use truepose_report::{Block, Chart, Figure, Page, Section, XySeries};

/// Percentile points of a histogram of ns values, in µs: 0 %, 90 %, 99 %, … in tenths of a
/// decade of 1/(1 − p), as far as the count resolves (at most 99.999 %).
pub fn percentile_points(h: &hdrhistogram::Histogram<u64>) -> Vec<(f64, f64)> {
    let n = h.len() as f64;
    (0..=50)
        .map(|k| 100.0 * (1.0 - 10f64.powf(-(k as f64) / 10.0)))
        .take_while(|p| k_resolved(*p, n))
        .map(|p| (p, h.value_at_quantile(p / 100.0) as f64 / 1e3))
        .chain(std::iter::once((100.0 * (1.0 - 1.0 / n.max(2.0)).min(0.999_99_f64), h.max() as f64 / 1e3)))
        .collect()
}

fn k_resolved(p: f64, n: f64) -> bool {
    1.0 / (1.0 - p / 100.0) <= n
}

/// A percentile-distribution figure of `stage` with one series per (name, histogram).
pub fn stage_figure(stage: Stage, id_prefix: &str, series: &[(String, &hdrhistogram::Histogram<u64>)]) -> Figure {
    Figure {
        id: format!("{id_prefix}{}", stage.name().replace('_', "-")),
        title: format!("{} — {}", stage.name(), stage.describe()),
        caption: format!(
            "Latency by percentile of {} (HdrHistogram's percentile distribution: x is 1/(1 − p) on a log scale).",
            stage.describe()
        ),
        x_label: "percentile".into(),
        y_label: "latency (µs)".into(),
        chart: Chart::PercentileDistribution {
            series: series.iter().map(|(name, h)| XySeries::line(name.clone(), percentile_points(h))).collect(),
        },
    }
}

fn f(v: f64) -> String {
    if !v.is_finite() {
        "—".into()
    } else if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// The stage table of a summary: one row per (configuration, stage).
pub fn stage_rows(s: &Summary) -> Vec<Vec<String>> {
    let mut rows = Vec::new();
    for c in &s.configurations {
        for st in Stage::ALL {
            if let Some(x) = c.stages.get(st.name()).filter(|x| x.count > 0) {
                rows.push(vec![
                    c.name.clone(),
                    st.name().to_owned(),
                    f(x.p50_us),
                    f(x.p90_us),
                    f(x.p99_us),
                    f(x.p99_9_us),
                    f(x.max_us),
                    x.count.to_string(),
                ]);
            }
        }
    }
    rows
}

/// The summary in words (what the command prints).
pub fn text(s: &Summary, dir: &Path) -> String {
    let mut t = String::new();
    let _ = writeln!(t, "truepose latency: {}, {} s per configuration", s.cell, s.duration_s);
    let m = &s.machine;
    let _ = writeln!(
        t,
        "  machine: {} × {}{}, kernel {} ({}), isolated CPUs {}, governor {}",
        m.cpus,
        m.cpu_model,
        if m.virtualized { " (virtualized)" } else { "" },
        m.kernel_release,
        m.preemption,
        m.isolated_cpus,
        m.governor
    );
    for c in &s.configurations {
        let rt = &c.real_time;
        let grant = |b: Option<bool>| b.map_or("—", |g| if g { "granted" } else { "refused" });
        let _ = writeln!(
            t,
            "  {}: {} — {} cycles in {:.1} s, {} overruns, {} states received, {} lost on the wire, telemetry dropped {}; SCHED_FIFO {}, mlockall {}, pinned {}",
            c.name,
            c.outcome,
            c.cycles,
            c.ran_s,
            c.overruns,
            c.states_received,
            c.states_lost,
            c.telemetry_dropped,
            grant(rt.sched_fifo),
            grant(rt.memory_locked),
            rt.pinned_cpu.map_or("—".to_owned(), |c| format!("CPU {c}"))
        );
        let _ = writeln!(
            t,
            "    {:<22} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}",
            "stage (µs)", "p50", "p90", "p99", "p99.9", "max", "n"
        );
        for st in Stage::ALL {
            if let Some(x) = c.stages.get(st.name()).filter(|x| x.count > 0) {
                let _ = writeln!(
                    t,
                    "    {:<22} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}",
                    st.name(),
                    f(x.p50_us),
                    f(x.p90_us),
                    f(x.p99_us),
                    f(x.p99_9_us),
                    f(x.max_us),
                    x.count
                );
            }
        }
    }
    for c in &s.configurations {
        let empty: Vec<&str> = c.stages.iter().filter(|(_, x)| x.count == 0).map(|(k, _)| k.as_str()).collect();
        if !empty.is_empty() {
            let _ = writeln!(
                t,
                "  {}: no values for {} (nothing of the kind happened in the run)",
                c.name,
                empty.join(", ")
            );
        }
    }
    if let Some(fl) = &s.floor {
        let _ = writeln!(
            t,
            "  machine floor ({:.0} s of fixed arithmetic every 2 ms; {}): p50 {} µs, p99.9 {} µs, max {} µs",
            fl.seconds,
            fl.conditions.join(", "),
            f(fl.work.p50_us),
            f(fl.work.p99_9_us),
            f(fl.work.max_us)
        );
    }
    if let Some(st) = &s.step_test {
        t.push_str(&step_text(st));
    }
    let _ = writeln!(
        t,
        "  wrote {} files in {}: latency.json, index.html, <configuration>/<stage>.hlog, …",
        s.files.len(),
        dir.display()
    );
    t
}

fn step_text(st: &super::StepSummary) -> String {
    let m = &st.measured;
    let g = |k: &str, sub: &str| m.get(k).and_then(|v| v.get(sub)).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
    let v = |k: &str| m.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
    let conf = |c: Option<f64>| c.map_or(String::new(), |c| format!(" (configured {c} ms)"));
    let below = v("servo_delay_below_resolution");
    let resolution = if below > 0.0 {
        format!(
            "; in {below} of {} steps the joints moved at the first state after the command: 0 within its {} ms period",
            v("steps"),
            f(v("state_period_ms"))
        )
    } else {
        String::new()
    };
    let stamps = v("exposure_stamp_offset_ms");
    format!(
        "  step test: {} steps of {} mm (joint 1 by {:.4}°)\n    servo delay (command → joints moving) {} ms ± {}{}{resolution}\n    servo time constant (to 63 %) {} ms ± {}{}\n    tracker delay (motion → sample on the bus) {} ms{}; exposure stamps vs motion {}{} ms\n    command → tracker shows the motion (threshold {} mm, noise {} mm 1σ) {} ms ± {}\n",
        v("steps"),
        v("step_mm"),
        v("joint1_step_deg"),
        f(g("servo_delay", "mean_ms")),
        f(g("servo_delay", "sd_ms")),
        conf(st.configured_servo_delay_ms),
        f(g("servo_time_constant", "mean_ms")),
        f(g("servo_time_constant", "sd_ms")),
        conf(st.configured_servo_tau_ms),
        f(v("tracker_delay_ms")),
        conf(st.configured_tracker_latency_ms),
        if stamps >= 0.0 { "+" } else { "" },
        f(stamps),
        f(v("threshold_mm")),
        f(v("tracker_noise_mm")),
        f(g("command_to_tracker", "mean_ms")),
        f(g("command_to_tracker", "sd_ms")),
    )
}

/// The page and figure files of a summary whose logs are in `dir` (index.html first).
pub fn page_files(
    s: &Summary,
    dir: &Path,
    floor: Option<&hdrhistogram::Histogram<u64>>,
    response: &[(f64, f64, f64)],
) -> Result<Vec<(String, Vec<u8>)>> {
    let mut logs = Vec::new();
    for c in &s.configurations {
        logs.push((c.name.clone(), read_stage_logs(&dir.join(&c.name))?));
    }
    let mut sections = vec![Section { title: "Machine".into(), blocks: vec![Block::KeyValues(s.machine.pairs())] }];
    let header: Vec<String> =
        ["configuration", "stage", "p50 µs", "p90 µs", "p99 µs", "p99.9 µs", "max µs", "n"].map(String::from).to_vec();
    let mut settings: Vec<(String, String)> =
        vec![("cell".into(), s.cell.clone()), ("seconds per configuration".into(), s.duration_s.to_string())];
    for c in &s.configurations {
        let rt = &c.real_time;
        settings.push((
            c.name.clone(),
            format!(
                "{} cycles, {} overruns, {} states lost; flags [{}]; SCHED_FIFO {}, mlockall {}",
                c.cycles,
                c.overruns,
                c.states_lost,
                c.flags.join(" "),
                rt.sched_fifo.map_or("—", |g| if g { "granted" } else { "refused" }),
                rt.memory_locked.map_or("—", |g| if g { "granted" } else { "refused" })
            ),
        ));
    }
    sections.push(Section {
        title: "Stages".into(),
        blocks: vec![Block::KeyValues(settings), Block::Table { header, rows: stage_rows(s) }],
    });
    let mut figures = Vec::new();
    for st in Stage::ALL {
        let series: Vec<(String, &hdrhistogram::Histogram<u64>)> = logs
            .iter()
            .filter_map(|(name, l)| l.get(st.name()).filter(|(h, _)| !h.is_empty()).map(|(h, _)| (name.clone(), h)))
            .collect();
        if !series.is_empty() {
            figures.push(Block::Figure(stage_figure(st, "", &series)));
        }
    }
    if let Some(fl) = floor {
        figures.push(Block::Figure(Figure {
            id: "floor".into(),
            title: "machine floor — fixed arithmetic every 2 ms on the loop's CPU".into(),
            caption: "What the machine itself gives: the same fixed work timed under SCHED_FIFO, no IPC.".into(),
            x_label: "percentile".into(),
            y_label: "latency (µs)".into(),
            chart: Chart::PercentileDistribution { series: vec![XySeries::line("floor", percentile_points(fl))] },
        }));
    }
    sections.push(Section { title: "Percentile distributions".into(), blocks: figures });
    if let Some(st) = &s.step_test {
        let mut blocks = vec![Block::Paragraph(step_text(st))];
        if !response.is_empty() {
            blocks.push(Block::Figure(Figure {
                id: "step-response".into(),
                title: "step response — joints reported and tracker, mean over the steps".into(),
                caption: "Share of the step against time since the command: the robot's reported joints (through the model) and the tracker's samples on the bus.".into(),
                x_label: "time since the command (ms)".into(),
                y_label: "share of the step".into(),
                chart: Chart::Lines {
                    series: vec![
                        XySeries::line("joints", response.iter().map(|r| (r.0, r.1)).collect()),
                        XySeries::markers("tracker", response.iter().map(|r| (r.0, r.2)).collect()),
                    ],
                    log_y: false,
                },
            }));
        }
        sections.push(Section { title: "Mechanical loop delay (step test)".into(), blocks });
    }
    let page = Page {
        title: format!("truepose latency — {}", s.cell),
        subtitle: format!("{} s per configuration; truepose {}", s.duration_s, s.truepose_version),
        sections,
    };
    Ok(truepose_report::render_page(&page)?)
}
