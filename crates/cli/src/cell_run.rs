//! A whole virtual cell in processes — `virtual-robot`, `tracker-sim` and `run` started from
//! this binary on a fresh domain — as `truepose demo`, the benchmarks and the tests run it.

use crate::inputs::pose_from_wxyz;
use crate::process::terminate;
use anyhow::{Context, Result};
use truepose_model::Pose;

/// A cell of three processes (virtual robot, tracker simulator, controller) started from this
/// binary, as `truepose demo` and the benchmarks run it.
#[derive(Debug)]
pub struct CellRun {
    /// The controller's report.
    pub report: truepose_controller::RunReport,
    /// The controller's summary line(s).
    pub summary: String,
    /// Ground truth: (stamp, tool pose) per robot cycle.
    pub truth: Vec<(u64, Pose)>,
    /// The controller's exit status (-1: killed by a signal).
    pub status: i32,
    /// When `tracker-sim` was started (CLOCK_MONOTONIC ns; its clock's drift counts from about
    /// then — it takes its own start a few ms later).
    pub tracker_started_ns: u64,
}

/// Runs `program` on a fresh domain: starts `exe virtual-robot` and `exe tracker-sim` (1 kHz),
/// then `exe run` with `run_extra`, waits for it, stops the others, and reads the report and the
/// ground truth. `exe` is the `truepose` binary; `sim_extra` goes to both simulators.
pub fn run_cell(
    exe: &std::path::Path,
    dir: &std::path::Path,
    tag: &str,
    calibration: &std::path::Path,
    program: &std::path::Path,
    run_extra: &[&str],
    sim_extra: &[&str],
) -> Result<CellRun> {
    run_cell_with_progress(exe, dir, tag, calibration, program, run_extra, sim_extra, None)
}

/// [`run_cell`], printing `label: target k/n` on standard error every 5 s while the controller runs.
#[allow(clippy::too_many_arguments)]
pub fn run_cell_with_progress(
    exe: &std::path::Path,
    dir: &std::path::Path,
    tag: &str,
    calibration: &std::path::Path,
    program: &std::path::Path,
    run_extra: &[&str],
    sim_extra: &[&str],
    progress: Option<&str>,
) -> Result<CellRun> {
    let domain = format!("c{}{tag}", std::process::id());
    let truth_path = dir.join(format!("truth-{tag}.csv"));
    let report_path = dir.join(format!("run-{tag}.json"));
    let quiet = || std::process::Stdio::null();
    let mut robot = std::process::Command::new(exe)
        .args(["virtual-robot", "--domain", &domain, "--truth-log"])
        .arg(&truth_path)
        .args(sim_extra)
        .stdout(quiet())
        .spawn()
        .context("starting virtual-robot")?;
    let tracker_started_ns = truepose_bus::now_ns();
    let mut tracker = std::process::Command::new(exe)
        .args(["tracker-sim", "--domain", &domain, "--rate-hz", "1000"])
        .args(sim_extra)
        .stdout(quiet())
        .spawn()
        .context("starting tracker-sim")?;
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut cmd = std::process::Command::new(exe);
    cmd.args(["run", "--quiet", "--domain", &domain, "--calibration"])
        .arg(calibration)
        .arg("--program")
        .arg(program)
        .arg("--report-json")
        .arg(&report_path);
    cmd.args(run_extra);
    let program_len = truepose_io::read_targets(program).map(|t| t.len()).unwrap_or(0);
    let watch = progress.map(|label| {
        crate::watch::ProgressWatch::start(&domain, label, program_len, std::time::Duration::from_secs(5))
    });
    let out = cmd.output().context("running the controller");
    if let Some(w) = watch {
        w.finish();
    }
    let out = out?;
    terminate(&mut tracker);
    terminate(&mut robot);
    let summary = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    let text =
        std::fs::read_to_string(&report_path).with_context(|| format!("{}: no report", report_path.display()))?;
    let report: truepose_controller::RunReport = serde_json::from_str(&text)?;
    let truth = std::fs::read_to_string(&truth_path)?
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<f64> = l.split(',').filter_map(|x| x.parse().ok()).collect();
            (f.len() == 8).then(|| (f[0] as u64, pose_from_wxyz([f[1], f[2], f[3]], [f[4], f[5], f[6], f[7]])))
        })
        .collect();
    Ok(CellRun { report, summary, truth, status: out.status.code().unwrap_or(-1), tracker_started_ns })
}

impl CellRun {
    /// The true tool pose just before target `index` was finished.
    pub fn truth_at_target(&self, index: usize) -> Option<Pose> {
        let done = self.report.targets.iter().find(|t| t.index == index)?.done_ns;
        self.truth.iter().filter(|(s, _)| *s < done).max_by_key(|(s, _)| *s).map(|(_, p)| *p)
    }
}
