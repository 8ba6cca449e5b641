//! The loop thread's real-time set-up and its wait: scheduling policy and priority, CPU affinity,
//! memory locking, timer slack, nice value, and the wait for the next deadline (sleep, or poll).
//!
//! Every system call goes through `rustix` or `thread-priority`; no unchecked code here.
//! Refusals (an unprivileged run asking for SCHED_FIFO) are reported, never fatal.

use std::num::NonZeroU64;
use thread_priority::unix::{
    RealtimeThreadSchedulePolicy, ScheduleParams, ThreadSchedulePolicy, set_thread_priority_and_policy,
    thread_native_id, thread_schedule_policy_param,
};
use thread_priority::{NormalThreadSchedulePolicy, ThreadPriority};
use truepose_bus::now_ns;

/// How the loop waits for its deadline.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Wait {
    /// Sleep until the spin window.
    Sleep,
    /// Poll until the spin window too, at normal priority; `Some(priority)`: the thread's
    /// SCHED_FIFO priority, taken back for the spin window and the cycle.
    Busy(Option<i32>),
}

fn os(e: thread_priority::Error) -> std::io::Error {
    match e {
        thread_priority::Error::OS(code) => std::io::Error::from_raw_os_error(code),
        other => std::io::Error::other(format!("{other:?}")),
    }
}

/// The calling thread's SCHED_FIFO priority, if it runs under SCHED_FIFO.
pub(crate) fn fifo_priority() -> Option<i32> {
    let (policy, param) = thread_schedule_policy_param(thread_native_id()).ok()?;
    (policy == ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo)).then_some(param.sched_priority)
}

/// Sets the calling thread's policy: SCHED_FIFO at `priority`, or SCHED_OTHER keeping the
/// thread's nice value.
pub(crate) fn set_policy(priority: Option<i32>) -> std::io::Result<()> {
    match priority {
        Some(p) => set_thread_priority_and_policy(
            thread_native_id(),
            ThreadPriority::from_posix(ScheduleParams { sched_priority: p }),
            ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
        )
        .map_err(os),
        None => {
            // thread-priority expresses a normal policy's priority as a nice value: keep ours.
            let tid = Some(rustix::thread::gettid());
            let nice = rustix::process::getpriority_process(tid)?;
            set_thread_priority_and_policy(
                thread_native_id(),
                ThreadPriority::Min,
                ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other),
            )
            .map_err(os)?;
            Ok(rustix::process::setpriority_process(tid, nice)?)
        }
    }
}

/// Sets the calling thread's nice value (−20 … 19; lowering it needs privileges).
pub(crate) fn set_nice(nice: i32) -> std::io::Result<()> {
    Ok(rustix::process::setpriority_process(Some(rustix::thread::gettid()), nice)?)
}

/// Sleeps end when asked, not up to 50 µs later (the default slack of a normal thread).
pub(crate) fn set_timer_slack_ns(ns: u64) -> std::io::Result<()> {
    Ok(rustix::thread::set_current_timer_slack(NonZeroU64::new(ns))?)
}

/// Lets the calling thread (and the threads it creates later) run on `cpus` only.
pub(crate) fn set_affinity(cpus: impl IntoIterator<Item = usize>) -> std::io::Result<()> {
    let mut set = rustix::thread::CpuSet::new();
    for c in cpus {
        if c >= rustix::thread::CpuSet::MAX_CPU {
            return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("CPU {c} does not exist")));
        }
        set.set(c);
    }
    Ok(rustix::thread::sched_setaffinity(None, &set)?)
}

/// Pins the calling thread (and the threads it creates later) to `cpu`.
pub fn pin_to_cpu(cpu: usize) -> std::io::Result<()> {
    set_affinity([cpu])
}

/// Real-time hardening of the calling thread: lock memory, SCHED_FIFO, pin to `cpu`.
/// Returns one line per step saying whether it took effect (unprivileged runs are refused).
pub fn harden(priority: i32, cpu: Option<usize>) -> Vec<String> {
    use rustix::mm::{MlockAllFlags, mlockall};
    let mut out = Vec::new();
    out.push(match mlockall(MlockAllFlags::CURRENT | MlockAllFlags::FUTURE) {
        Ok(()) => "mlockall: locked".into(),
        Err(e) => format!("mlockall: refused ({})", std::io::Error::from(e)),
    });
    out.push(match set_policy(Some(priority)) {
        Ok(()) => format!("SCHED_FIFO priority {priority}: set"),
        Err(e) => format!("SCHED_FIFO: refused ({e})"),
    });
    if let Some(c) = cpu {
        out.push(match pin_to_cpu(c) {
            Ok(()) => format!("pinned to CPU {c}"),
            Err(e) => format!("affinity: refused ({e})"),
        });
    }
    out
}

/// Returns the calling thread to normal scheduling on every CPU but the loop's (`rt_cpu`, when
/// there is another): a thread inherits SCHED_FIFO and the affinity of the real-time thread that
/// spawned it, and must neither compete with it nor leave its caches to it cold.
pub(crate) fn unharden(rt_cpu: Option<usize>) {
    let _ = set_policy(None);
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    let _ = set_affinity((0..n).filter(|&c| n == 1 || Some(c) != rt_cpu));
}

/// Sleeps until `deadline_ns` on `CLOCK_MONOTONIC` (the bus's clock).
fn sleep_until(deadline_ns: u64) {
    let ts = rustix::time::Timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as i64,
        tv_nsec: (deadline_ns % 1_000_000_000) as _,
    };
    // An interrupted sleep is followed by the spin to the deadline: nothing to retry.
    let _ = rustix::thread::clock_nanosleep_absolute(rustix::thread::ClockId::Monotonic, &ts);
}

/// Waits until `spin_ns` before the deadline (sleeping, or polling at normal priority), then
/// spins to it calling `poll`: the wake-up latency of a sleeping (virtual) CPU is paid before the
/// deadline instead of after it, and the inputs arriving in the spin are handled when they arrive.
/// Stops at `poll`'s first error.
pub(crate) fn wait_until<E>(
    deadline_ns: u64,
    spin_ns: u64,
    wait: Wait,
    mut poll: impl FnMut() -> Result<(), E>,
) -> Result<(), E> {
    let wake = deadline_ns.saturating_sub(spin_ns);
    match wait {
        Wait::Sleep => sleep_until(wake),
        Wait::Busy(priority) => {
            if now_ns() < wake {
                if priority.is_some() {
                    let _ = set_policy(None);
                }
                let mut r: Result<(), E> = Ok(());
                while r.is_ok() && now_ns() < wake {
                    r = poll();
                    std::hint::spin_loop();
                }
                if priority.is_some() {
                    let _ = set_policy(priority); // it held this policy before: permitted
                }
                r?;
            }
        }
    }
    while now_ns() < deadline_ns {
        poll()?;
        std::hint::spin_loop();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEADLINE_NS: u64 = 30_000_000;
    const SPIN_NS: u64 = 15_000_000;

    /// (first poll, last poll, polls, returned) in ns relative to the call, waiting 30 ms with a
    /// 15 ms spin window (wide: a loaded test machine may wake a sleeper milliseconds late).
    fn waited(wait: Wait) -> (u64, u64, u64, u64) {
        let t0 = now_ns();
        let (mut first, mut last, mut n) = (0, 0, 0u64);
        wait_until::<()>(t0 + DEADLINE_NS, SPIN_NS, wait, || {
            let t = now_ns() - t0;
            if n == 0 {
                first = t;
            }
            last = t;
            n += 1;
            Ok(())
        })
        .unwrap();
        (first, last, n, now_ns() - t0)
    }

    #[test]
    fn sleeping_polls_only_in_the_spin_window_and_busy_polls_all_along() {
        let window = DEADLINE_NS - SPIN_NS;
        let (first, last, n, back) = waited(Wait::Sleep);
        assert!(first >= window, "a sleeping wait polls from the window on (first poll at {first} ns)");
        assert!(n >= 1 && back >= DEADLINE_NS, "{n} polls, back at {back} ns");
        assert!(last < back, "no poll after the deadline");
        let (first, _, n, back) = waited(Wait::Busy(None));
        assert!(first < window, "a busy wait polls from the start (first poll at {first} ns)");
        assert!(n > 100 && back >= DEADLINE_NS, "{n} polls, back at {back} ns");
    }

    #[test]
    fn a_failing_poll_ends_the_wait_with_its_error() {
        for wait in [Wait::Sleep, Wait::Busy(None)] {
            let t0 = now_ns();
            let mut n = 0;
            // Sleeping 5 ms, then a 45 ms window: the third poll fails well before the deadline.
            let r = wait_until(t0 + 50_000_000, 45_000_000, wait, || {
                n += 1;
                if n == 3 { Err("link down") } else { Ok(()) }
            });
            assert_eq!(r, Err("link down"), "{wait:?}");
            // Ended at the error: not one more poll (the spin to the deadline polls continuously).
            assert_eq!(n, 3, "no poll after the error");
        }
    }

    #[test]
    fn the_nice_value_survives_a_return_to_normal_scheduling() {
        let tid = Some(rustix::thread::gettid());
        let before = rustix::process::getpriority_process(tid).unwrap();
        // Raising the nice value needs no privilege.
        set_nice(before + 1).unwrap();
        set_policy(None).unwrap();
        assert_eq!(rustix::process::getpriority_process(tid).unwrap(), before + 1);
        assert!(fifo_priority().is_none());
    }
}
