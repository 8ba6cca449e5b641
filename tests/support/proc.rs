//! A child `truepose` process for the end-to-end tests: output to a log file, stopped with
//! SIGTERM (then SIGKILL) when dropped; scratch directories. Included by `tests/online.rs` and
//! `tests/links.rs`.

use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// A path as `&str` (the tests' paths are UTF-8).
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A fresh scratch directory `truepose-{suite}-{name}-{pid}` in the temporary directory.
pub fn scratch(suite: &str, name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("truepose-{suite}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_truepose");

/// A running `truepose` child.
pub struct Proc(pub Child);

impl Proc {
    /// Starts `truepose args…` with stdout and stderr to `log`.
    pub fn spawn(args: &[&str], log: &Path) -> Proc {
        let out = std::fs::File::create(log).unwrap();
        Proc(Command::new(BIN).args(args).stdout(out.try_clone().unwrap()).stderr(out).spawn().expect("spawn"))
    }

    /// Sends `sig`.
    pub fn signal(&self, sig: rustix::process::Signal) {
        signal(&self.0, sig);
    }

    /// SIGTERM, then SIGKILL after 5 s.
    pub fn terminate(&mut self) {
        self.signal(rustix::process::Signal::TERM);
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if self.0.try_wait().unwrap().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }

    /// Waits for exit under a watchdog; returns success.
    #[allow(dead_code)]
    /// Waits for the exit status (`None`: killed by a signal), at most `timeout` (then kills).
    pub fn wait_code(&mut self, timeout: Duration) -> Option<i32> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(s) = self.0.try_wait().unwrap() {
                return s.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        panic!("watchdog: process did not finish within {timeout:?}");
    }

    pub fn wait(&mut self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(s) = self.0.try_wait().unwrap() {
                return s.success();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        panic!("watchdog: process did not finish within {timeout:?}");
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            self.terminate();
        }
    }
}

/// Sends `sig` to a child.
pub fn signal(child: &std::process::Child, sig: rustix::process::Signal) {
    if let Some(pid) = rustix::process::Pid::from_raw(child.id() as i32) {
        let _ = rustix::process::kill_process(pid, sig);
    }
}
