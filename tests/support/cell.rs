//! The virtual cell in processes for the end-to-end tests: `virtual-robot`, `tracker-sim` and
//! `run` on a fresh domain, with actions triggered by the controller's own status (target index,
//! phase), never by the clock. Included by `tests/online.rs` and `tests/safety.rs`.

#![allow(dead_code)]

use super::proc::{BIN, Proc, s};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// The demo's calibration and multi-hole program (tool targets in the tracker frame).
pub fn prepare(dir: &Path) {
    prepare_on(dir, None);
}

/// As [`prepare`], on the virtual cell of `truth` (the embedded one when `None`).
pub fn prepare_on(dir: &Path, truth: Option<&Path>) {
    let mut args = vec!["demo", "--dir", s(dir), "--skip-online"];
    if let Some(t) = truth {
        args.extend_from_slice(&["--truth", s(t)]);
    }
    let o = Command::new(BIN).args(&args).stdout(Stdio::null()).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

pub struct Outcome {
    /// The controller's exit status was 0.
    pub ok: bool,
    /// Its exit status.
    pub code: Option<i32>,
    /// Its report (`--report-json`).
    pub report: serde_json::Value,
    /// The virtual robot's ground truth: (stamp, tool x y z qw qx qy qz).
    pub truth: Vec<(u64, [f64; 7])>,
    /// When the action of [`Spec::at`] was taken (CLOCK_MONOTONIC ns).
    pub acted_ns: Option<u64>,
    /// The controller's log (stdout and stderr).
    pub log: String,
}

/// One run: robot + tracker + controller on a fresh domain.
pub fn run_cell(dir: &Path, tag: &str, program: &Path, run_extra: &[&str], tracker_extra: &[&str]) -> Outcome {
    run_spec(dir, &Spec { tag, program, run_extra, tracker_extra, ..Spec::default() })
}

/// Something the test does to the cell, once the controller's status shows a state.
#[derive(Debug, Clone, Copy)]
pub enum Act {
    /// SIGKILL the tracker (a dead publisher, no goodbye).
    KillTracker,
    /// SIGSTOP the tracker (alive, silent); it is continued before it is stopped.
    StopTracker,
    /// SIGKILL the virtual robot.
    KillRobot,
    /// SIGINT the controller.
    Interrupt,
    /// Start a second controller on the same domain; its exit status and log are kept.
    SecondController,
}

/// When to act: the controller's status reports target `target` (or a later one) in `phase`
/// (any phase when `None`; `truepose_bus::status::PHASE_*`).
#[derive(Debug, Clone, Copy)]
pub struct At {
    /// Target index.
    pub target: u32,
    /// Phase.
    pub phase: Option<u32>,
    /// What to do.
    pub act: Act,
}

/// What one run does besides the defaults.
pub struct Spec<'a> {
    /// Names the domain and the files.
    pub tag: &'a str,
    /// The targets CSV.
    pub program: &'a Path,
    /// Stream the program with `truepose send-program` instead of `--program`.
    pub streamed: bool,
    /// More flags for `run`.
    pub run_extra: &'a [&'a str],
    /// More flags for `tracker-sim`.
    pub tracker_extra: &'a [&'a str],
    /// More flags for `virtual-robot`.
    pub robot_extra: &'a [&'a str],
    /// An action triggered by the controller's status.
    pub at: Option<At>,
    /// Pass `--branch right,up,noflip` (the demo's branch).
    pub branch: bool,
    /// The simulators' virtual-cell file (the embedded one when `None`).
    pub truth: Option<&'a Path>,
    /// Start no tracker at all.
    pub no_tracker: bool,
}

impl Default for Spec<'_> {
    fn default() -> Self {
        Spec {
            tag: "",
            program: Path::new(""),
            streamed: false,
            run_extra: &[],
            tracker_extra: &[],
            robot_extra: &[],
            at: None,
            branch: true,
            truth: None,
            no_tracker: false,
        }
    }
}

/// Cells running at once in one test binary: each is three processes with a 500 Hz and a 1 kHz
/// one; more than this on a 2-core machine starves them (a robot silent for its 100 ms timeout).
const CELLS_AT_ONCE: usize = 2;

static RUNNING: std::sync::Mutex<usize> = std::sync::Mutex::new(0);
static FREED: std::sync::Condvar = std::sync::Condvar::new();

/// A slot among [`CELLS_AT_ONCE`], held while a cell runs.
pub struct Slot;

impl Slot {
    /// Waits for a free slot (a test that starts its own cell holds one too).
    pub fn take() -> Slot {
        let mut n = RUNNING.lock().unwrap_or_else(|p| p.into_inner());
        while *n >= CELLS_AT_ONCE {
            n = FREED.wait(n).unwrap_or_else(|p| p.into_inner());
        }
        *n += 1;
        Slot
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        *RUNNING.lock().unwrap_or_else(|p| p.into_inner()) -= 1;
        FREED.notify_one();
    }
}

pub fn run_spec(dir: &Path, spec: &Spec<'_>) -> Outcome {
    let _slot = Slot::take();
    let Spec { tag, program, run_extra, tracker_extra, .. } = *spec;
    let domain = format!("e{}{}", std::process::id(), tag);
    let truth = dir.join(format!("truth-{tag}.csv"));
    let report = dir.join(format!("report-{tag}.json"));
    let cell: Vec<&str> = spec.truth.map_or(vec![], |t| vec!["--truth", s(t)]);
    let mut rargs = vec!["virtual-robot", "--domain", &domain, "--truth-log", s(&truth)];
    rargs.extend_from_slice(&cell);
    rargs.extend_from_slice(spec.robot_extra);
    let mut robot = Proc::spawn(&rargs, &dir.join(format!("robot-{tag}.log")));
    let mut targs = vec!["tracker-sim", "--domain", &domain, "--rate-hz", "1000"];
    targs.extend_from_slice(&cell);
    targs.extend_from_slice(tracker_extra);
    let mut tracker = (!spec.no_tracker).then(|| Proc::spawn(&targs, &dir.join(format!("tracker-{tag}.log"))));
    // The controller waits for the robot's first state (and, with feedback, the tracker's first
    // sample): no head start needed.
    let cal = dir.join("cal.json");
    let mut rargs = vec!["run", "--domain", &domain, "--calibration", s(&cal), "--report-json", s(&report)];
    if spec.branch {
        rargs.extend_from_slice(&["--branch", "right,up,noflip"]);
    }
    // Two cells share two cores with the test runner: a robot process may be descheduled for
    // more than the default 100 ms (seen once in CI); 300 ms keeps a dead robot detected.
    rargs.extend_from_slice(&["--robot-timeout-ms", "300"]);
    if spec.streamed {
        rargs.push("--program-service");
    } else {
        rargs.extend_from_slice(&["--program", s(program)]);
    }
    rargs.extend_from_slice(run_extra);
    let mut ctl = Proc::spawn(&rargs, &dir.join(format!("run-{tag}.log")));
    let mut sender = spec.streamed.then(|| {
        Proc::spawn(
            &["send-program", "--domain", &domain, "--program", s(program)],
            &dir.join(format!("send-{tag}.log")),
        )
    });
    let mut acted_ns = None;
    let mut second = None;
    if let Some(at) = spec.at {
        let bus = truepose_bus::Bus::new(&domain, "test-trigger").unwrap();
        let status = bus.subscriber::<truepose_bus::ControllerStatus>(truepose_bus::Service::Status).unwrap();
        let t0 = std::time::Instant::now();
        'wait: while t0.elapsed() < Duration::from_secs(120) {
            while let Some(st) = status.try_recv().unwrap() {
                if st.target_index >= at.target && at.phase.is_none_or(|p| st.phase == p) {
                    break 'wait;
                }
            }
            assert!(ctl.0.try_wait().unwrap().is_none(), "the controller ended before the trigger");
            std::thread::sleep(Duration::from_millis(1));
        }
        acted_ns = Some(truepose_bus::now_ns());
        match at.act {
            Act::KillTracker => {
                let t = tracker.as_mut().unwrap();
                let _ = t.0.kill();
                let _ = t.0.wait();
            }
            Act::StopTracker => tracker.as_ref().unwrap().signal(rustix::process::Signal::STOP),
            Act::KillRobot => {
                let _ = robot.0.kill();
                let _ = robot.0.wait();
            }
            Act::Interrupt => ctl.signal(rustix::process::Signal::INT),
            Act::SecondController => {
                let mut args = rargs.clone();
                let other = dir.join(format!("report-{tag}-second.json"));
                if let Some(i) = args.iter().position(|a| *a == "--report-json") {
                    args[i + 1] = s(&other);
                }
                let o = Command::new(BIN).args(&args).output().unwrap();
                second = Some((
                    o.status.code(),
                    String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr),
                    truepose_bus::now_ns(),
                ));
            }
        }
    }
    let ok = ctl.wait_code(Duration::from_secs(150));
    if let Some(sender) = sender.as_mut() {
        assert!(sender.wait(Duration::from_secs(10)), "send-program failed");
    }
    if let Some(t) = tracker.as_mut() {
        t.signal(rustix::process::Signal::CONT);
        t.terminate();
    }
    robot.terminate();
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let truth = std::fs::read_to_string(&truth)
        .unwrap()
        .lines()
        .skip(1)
        .filter_map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v.len() == 8).then(|| (v[0].parse().unwrap(), std::array::from_fn(|i| v[i + 1].parse().unwrap())))
        })
        .collect();
    let log = std::fs::read_to_string(dir.join(format!("run-{tag}.log"))).unwrap_or_default();
    if let Some((code, text, at)) = second {
        std::fs::write(dir.join(format!("second-{tag}.log")), format!("{code:?} {at}\n{text}")).unwrap();
    }
    if tracker.is_some() {
        check_tracker_clock(dir, tag, &report);
    }
    Outcome { ok: ok == Some(0), code: ok, report, truth, acted_ns, log }
}

/// The tracker clock's true offset from the robot's (ms) at `at_ns`, from what `tracker-sim`
/// said at its start in `tracker-{tag}.log`: `clock +2 ms at T0 ns drifting +50 ppm`.
pub fn tracker_clock_truth(dir: &Path, tag: &str, at_ns: f64) -> f64 {
    let log = std::fs::read_to_string(dir.join(format!("tracker-{tag}.log"))).unwrap();
    let line = log.lines().find(|l| l.contains(" ns drifting ")).unwrap_or_else(|| panic!("no clock line: {log}"));
    let field = |before: &str, after: &str| -> f64 {
        let rest = line.rsplit_once(before).unwrap_or_else(|| panic!("{line}")).1;
        rest.split(after).next().unwrap().trim().parse().unwrap_or_else(|e| panic!("{line}: {e}"))
    };
    let (offset_ms, t0, ppm) = (field("clock ", " ms at "), field(" ms at ", " ns"), field(" drifting ", " ppm"));
    offset_ms + ppm * 1e-6 * (at_ns - t0) / 1e6
}

/// Every run with a tracker: a clock estimate in use is the true one (within 0.3 ms or 3σ) —
/// never a wrong value held with confidence.
fn check_tracker_clock(dir: &Path, tag: &str, report: &serde_json::Value) {
    let c = &report["tracker_clock"];
    if c["applied"] != true {
        return;
    }
    let truth = tracker_clock_truth(dir, tag, c["at_ns"].as_f64().unwrap());
    let (est, sigma) = (c["offset_ms"].as_f64().unwrap(), c["sigma_ms"].as_f64().unwrap());
    assert!(
        (est - truth).abs() <= (3.0 * sigma).max(0.3),
        "run {tag}: tracker clock estimated {est} ms, true {truth} ms: {c}"
    );
}

pub fn read_targets(path: &Path) -> Vec<[f64; 7]> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            std::array::from_fn(|i| v[i])
        })
        .collect()
}

/// True tool pose error at the time a target was finished: (position mm, lateral mm, angle deg).
pub fn truth_error(o: &Outcome, target: &[f64; 7], done_ns: u64) -> (f64, f64, f64) {
    // The last true pose before the target was finished (right after, the robot moves on).
    let (_, t) = o.truth.iter().filter(|(stamp, _)| *stamp < done_ns).max_by_key(|(stamp, _)| *stamp).unwrap();
    let d = [t[0] - target[0], t[1] - target[1], t[2] - target[2]];
    let qt =
        nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(target[3], target[4], target[5], target[6]));
    let qr = nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(t[3], t[4], t[5], t[6]));
    let axis = qt * nalgebra::Vector3::z();
    let dv = nalgebra::Vector3::new(d[0], d[1], d[2]);
    let lateral = (dv - dv.dot(&axis) * axis).norm();
    (dv.norm(), lateral, (qr * nalgebra::Vector3::z()).angle(&axis).to_degrees())
}

pub fn flags(o: &Outcome) -> u64 {
    o.report["flags_seen"].as_u64().unwrap()
}

pub fn write_targets(path: &Path, rows: &[[f64; 7]]) {
    let mut t = String::from("x_mm,y_mm,z_mm,qw,qx,qy,qz\n");
    for r in rows {
        t.push_str(&r.iter().map(|v| format!("{v:.9}")).collect::<Vec<_>>().join(","));
        t.push('\n');
    }
    std::fs::write(path, t).unwrap();
}
