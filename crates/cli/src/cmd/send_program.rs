//! `truepose send-program`: streams a program (targets CSV) to a controller started with
//! `run --program-service`, over the targets service.

use crate::args::BusOptions;
use crate::inputs::wxyz_of;
use crate::process::stop_flag;
use anyhow::{Result, bail};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use truepose_bus::{Bus, ControllerStatus, Service, Target, now_ns};

/// Stream a program (targets CSV) to a controller started with `run --program-service`.
#[derive(clap::Args, Debug, Clone)]
pub struct SendProgramArgs {
    #[command(flatten)]
    pub bus: BusOptions,
    /// Targets CSV (x_mm,y_mm,z_mm,qw,qx,qy,qz) in the tracker frame.
    #[arg(long)]
    pub program: PathBuf,
    /// Wait this long for the controller (s).
    #[arg(long, default_value_t = 10.0)]
    pub timeout_s: f64,
}

/// `truepose send-program`: streams a targets CSV to the controller over the targets service,
/// keeping at most [`SEND_AHEAD`] targets ahead of what the controller reports received.
pub fn run(args: &SendProgramArgs) -> Result<String> {
    let (domain, program, timeout_s) = (&args.bus.domain, &args.program, args.timeout_s);
    let stop = stop_flag()?;
    let poses = truepose_io::read_poses(program)?;
    if poses.is_empty() {
        bail!("{}: no targets", program.display());
    }
    let bus = Bus::new(domain, "send-program")?;
    let out = bus.publisher::<Target>(Service::Targets)?;
    let status = bus.subscriber::<ControllerStatus>(Service::Status)?;
    // The program's id is the time the controller was first heard: after the controller's start,
    // which is how it tells this program from an older one in the service's history.
    let mut program_id = 0;
    let t0 = now_ns();
    let (mut sent, mut received) = (0usize, None::<usize>);
    while sent < poses.len() {
        if stop.load(Ordering::Relaxed) {
            bail!("stopped after sending {sent} of {} targets", poses.len());
        }
        while let Some(s) = status.try_recv()? {
            if s.stamp_ns > t0 {
                received = Some(s.program_len as usize);
            }
        }
        if received.is_some() && program_id == 0 {
            program_id = now_ns();
        }
        let Some(have) = received else {
            if (now_ns() - t0) as f64 * 1e-9 > timeout_s {
                bail!("no controller on domain `{domain}` within {timeout_s} s");
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
            continue;
        };
        while sent < poses.len() && sent < have + SEND_AHEAD {
            let (p, _) = &poses[sent];
            out.send(Target {
                index: sent as u64,
                program_id,
                position_mm: p.translation.vector.into(),
                quaternion: wxyz_of(p),
                flags: if sent + 1 == poses.len() { Target::LAST } else { 0 },
                reserved: 0,
            })?;
            sent += 1;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    Ok(format!("send-program: {sent} targets sent to domain `{domain}`\n"))
}

/// Targets `send-program` keeps in flight (half the targets service's queue).
pub const SEND_AHEAD: usize = 256;
