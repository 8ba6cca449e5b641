//! What the machine is, as far as latency goes: CPU, cores, kernel and its preemption model,
//! isolated CPUs, the frequency governor, the kernel's real-time throttling. Read from /proc and
//! /sys; what the machine does not expose is said so, never guessed.

use serde::{Deserialize, Serialize};

/// The machine a latency run measured.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Machine {
    /// Host name.
    pub hostname: String,
    /// CPU model (`/proc/cpuinfo`).
    pub cpu_model: String,
    /// CPUs this process may use.
    pub cpus: usize,
    /// Running under a hypervisor (the `hypervisor` CPU flag).
    pub virtualized: bool,
    /// Kernel release (`uname -r`).
    pub kernel_release: String,
    /// Kernel build string (`uname -v`).
    pub kernel_version: String,
    /// Preemption model: `PREEMPT_RT`, `PREEMPT_DYNAMIC (…)`, `PREEMPT`, or `none/voluntary`.
    pub preemption: String,
    /// Isolated CPUs (`isolcpus`), `none` when empty.
    pub isolated_cpus: String,
    /// Tickless CPUs (`nohz_full`), `none` when empty.
    pub nohz_full: String,
    /// CPU frequency governor of CPU 0, or why it is unknown.
    pub governor: String,
    /// Real-time throttling: `sched_rt_runtime_us` of `sched_rt_period_us`.
    pub rt_throttling: String,
}

fn read(path: &str) -> Option<String> {
    std::fs::read_to_string(path).ok().map(|s| s.trim().to_owned())
}

impl Machine {
    /// This machine.
    pub fn here() -> Self {
        let info = read("/proc/cpuinfo").unwrap_or_default();
        let field = |name: &str| {
            info.lines().find(|l| l.starts_with(name)).and_then(|l| l.split(':').nth(1)).map(|s| s.trim().to_owned())
        };
        let version = read("/proc/sys/kernel/version").unwrap_or_default();
        let preemption = if read("/sys/kernel/realtime").as_deref() == Some("1") || version.contains("PREEMPT_RT") {
            "PREEMPT_RT".to_owned()
        } else if version.contains("PREEMPT_DYNAMIC") {
            // The mode in force is in debugfs (root, mounted); the build alone says "dynamic".
            match read("/sys/kernel/debug/sched/preempt") {
                Some(m) => format!("PREEMPT_DYNAMIC ({m})"),
                None => "PREEMPT_DYNAMIC (mode not readable: debugfs)".to_owned(),
            }
        } else if version.contains("PREEMPT") {
            "PREEMPT".to_owned()
        } else {
            "none/voluntary".to_owned()
        };
        let list = |p: &str| match read(p) {
            Some(s) if !s.is_empty() => s,
            Some(_) => "none".to_owned(),
            None => "not exposed".to_owned(),
        };
        Machine {
            hostname: read("/proc/sys/kernel/hostname").unwrap_or_else(|| "unknown".into()),
            cpu_model: field("model name").unwrap_or_else(|| "unknown".into()),
            cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
            virtualized: field("flags").is_some_and(|f| f.split_whitespace().any(|x| x == "hypervisor")),
            kernel_release: read("/proc/sys/kernel/osrelease").unwrap_or_else(|| "unknown".into()),
            kernel_version: version,
            preemption,
            isolated_cpus: list("/sys/devices/system/cpu/isolated"),
            nohz_full: list("/sys/devices/system/cpu/nohz_full"),
            governor: read("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor")
                .unwrap_or_else(|| "not exposed (no cpufreq: a virtual machine, or fixed frequency)".into()),
            rt_throttling: match (
                read("/proc/sys/kernel/sched_rt_runtime_us"),
                read("/proc/sys/kernel/sched_rt_period_us"),
            ) {
                (Some(r), Some(p)) if r == "-1" => format!("off (period {p} µs)"),
                (Some(r), Some(p)) => format!("{r} µs of every {p} µs"),
                _ => "not exposed".into(),
            },
        }
    }

    /// The description as name–value pairs.
    pub fn pairs(&self) -> Vec<(String, String)> {
        vec![
            ("host".into(), self.hostname.clone()),
            (
                "CPU".into(),
                format!("{} × {}{}", self.cpus, self.cpu_model, if self.virtualized { " (virtualized)" } else { "" }),
            ),
            ("kernel".into(), format!("{} {}", self.kernel_release, self.kernel_version)),
            ("preemption".into(), self.preemption.clone()),
            ("isolated CPUs".into(), self.isolated_cpus.clone()),
            ("nohz_full".into(), self.nohz_full.clone()),
            ("frequency governor".into(), self.governor.clone()),
            ("real-time throttling".into(), self.rt_throttling.clone()),
        ]
    }
}
