//! `truepose tracker-sim`: the simulated tracker of the virtual cell as its own process. It
//! observes the virtual robot's true marker pose (the truth service), adds the virtual cell's
//! tracker noise (`truepose_sim::TrackerNoise`: by distance, and orientation), latency and
//! dropouts, and publishes tracker samples with their exposure time — or serves them as NatNet.

use crate::args::{BusOptions, TruthOptions, pin};
use crate::inputs::{pose_from_wxyz, wxyz_of};
use crate::process::{elapsed_s, sleep_until, stop_flag, within};
use anyhow::{Context, Result, anyhow, bail};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand::RngExt;
use std::collections::VecDeque;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::sync::atomic::Ordering;
use truepose_bus::{Bus, GroundTruth, Service, TrackerSample, now_ns};
use truepose_model::Pose;

/// Ground-truth states kept to match an exposure time (about 2 s at 500 Hz).
const RING: usize = 1024;
/// Exposures kept waiting for the robot's state of their instant (0.25 s at 1 kHz); the oldest
/// is dropped beyond that (counted as a dropped frame).
const WAITING: usize = 256;
/// How long past the robot's newest state an exposure waits for the next one (ns): a robot
/// silent for longer stands still (stopped, or gone), and its last state is what is seen.
const WAIT_FOR_TRUTH_NS: u64 = 50_000_000;

/// The simulated tracker as its own process: publishes marker samples of the virtual cell.
#[derive(clap::Args, Debug, Clone)]
pub struct TrackerSimArgs {
    #[command(flatten)]
    pub bus: BusOptions,
    #[command(flatten)]
    pub truth: TruthOptions,
    /// Seed of the noise.
    #[arg(long, default_value_t = 2)]
    pub seed: u64,
    /// Sample rate (Hz, up to 1000); the virtual cell's (40) when absent.
    #[arg(long, value_parser = crate::args::rate_hz)]
    pub rate_hz: Option<f64>,
    /// Exposure-to-publish latency (ms); the virtual cell's (3) when absent.
    #[arg(long)]
    pub latency_ms: Option<f64>,
    /// Probability of an occluded sample; the virtual cell's (0.01) when absent.
    #[arg(long)]
    pub dropout: Option<f64>,
    /// Orientation noise, 1σ per axis (deg); the virtual cell's when absent.
    #[arg(long)]
    pub orientation_sigma_deg: Option<f64>,
    /// The tracker clock's offset from the robot's at the start (ms, positive: ahead); the
    /// virtual cell's when absent.
    #[arg(long, allow_hyphen_values = true)]
    pub clock_offset_ms: Option<f64>,
    /// The tracker clock's drift (ppm, positive: fast); the virtual cell's when absent.
    #[arg(long, allow_hyphen_values = true)]
    pub clock_drift_ppm: Option<f64>,
    /// Fault injection: after this many seconds keep publishing one old sample.
    #[arg(long)]
    pub freeze_after_s: Option<f64>,
    /// Fault injection: at this time add --outlier-mm to --outlier-count samples.
    #[arg(long)]
    pub outlier_at_s: Option<f64>,
    /// Fault injection: add --outlier-mm to --outlier-count samples once the controller's status
    /// reports this target index (the trigger is the controller's state, not the clock).
    #[arg(long)]
    pub outlier_at_target: Option<u32>,
    /// Fault injection: keep publishing one old sample once the controller reports this target.
    #[arg(long)]
    pub freeze_at_target: Option<u32>,
    /// Fault injection: publish --inject-count corrupt samples (nan, inf, zero-quat, future),
    /// marked valid, once the controller reports target --inject-at-target.
    #[arg(long, value_parser = ["nan", "inf", "zero-quat", "future"])]
    pub inject: Option<String>,
    /// The target index at which --inject starts.
    #[arg(long, default_value_t = 1)]
    pub inject_at_target: u32,
    /// Corrupt samples to publish with --inject.
    #[arg(long, default_value_t = 50)]
    pub inject_count: u32,
    /// Size of the outlier burst (mm).
    #[arg(long, default_value_t = 5.0)]
    pub outlier_mm: f64,
    /// Samples in the outlier burst.
    #[arg(long, default_value_t = 20)]
    pub outlier_count: u32,
    /// Stop after this many seconds (0: on SIGINT/SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    pub duration_s: f64,
    /// Pin the process to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Serve the samples as an OptiTrack NatNet stream instead of publishing them on the bus
    /// (read them with `tracker-bridge`).
    #[arg(long)]
    pub natnet: bool,
    /// NatNet command address (Motive: port 1510).
    #[arg(long, default_value = "127.0.0.1:1510", requires = "natnet", value_parser = crate::args::natnet_addr)]
    pub natnet_addr: SocketAddr,
    /// NatNet stream version: 3.0, 3.1, 4.0, 4.1, 4.2.
    #[arg(long, default_value = "4.1", requires = "natnet", value_parser = crate::args::natnet_version)]
    pub natnet_version: [u8; 4],
    /// Stream to a multicast group GROUP:PORT (e.g. 239.255.42.99:1511) instead of unicast.
    #[arg(long, requires = "natnet", value_parser = crate::args::multicast_group)]
    pub multicast: Option<SocketAddrV4>,
    /// Interface address for multicast.
    #[arg(long, default_value = "127.0.0.1")]
    pub iface: Ipv4Addr,
}

/// How `tracker-sim --natnet` serves.
#[derive(Debug, Clone)]
pub struct NatNetServe {
    /// Command socket address (port 1510 on Motive).
    pub addr: std::net::SocketAddr,
    /// Stream version (3.x or 4.x).
    pub version: [u8; 4],
    /// Multicast: group, data port, interface; unicast when absent.
    pub multicast: Option<(std::net::Ipv4Addr, u16, std::net::Ipv4Addr)>,
}

/// Where samples go: the bus, or a NatNet stream in the cell's NatNet frame.
#[allow(clippy::large_enum_variant)] // one per process, never moved
enum TrackerOut {
    Bus(truepose_bus::Publisher<TrackerSample>),
    NatNet { server: truepose_natnet::Server, natnet_from_tracker: Pose, rigid_body_id: i32 },
}

impl TrackerOut {
    fn send(&mut self, s: &TrackerSample) -> Result<()> {
        match self {
            TrackerOut::Bus(p) => Ok(p.send(*s)?),
            TrackerOut::NatNet { server, natnet_from_tracker, rigid_body_id } => {
                server.poll()?;
                let pose = *natnet_from_tracker * pose_from_wxyz(s.position_mm, s.quaternion);
                let p = pose.translation.vector / 1000.0;
                let [qw, qx, qy, qz] = wxyz_of(&pose);
                let frame = truepose_natnet::Frame {
                    frame_number: s.seq as i32,
                    rigid_bodies: vec![truepose_natnet::RigidBody {
                        id: *rigid_body_id,
                        position_m: [p.x as f32, p.y as f32, p.z as f32],
                        quaternion_xyzw: [qx as f32, qy as f32, qz as f32, qw as f32],
                        mean_error_m: 0.0001,
                        params: i16::from(s.valid != 0),
                    }],
                    timestamp_s: s.exposure_ns as f64 * 1e-9,
                    // Ticks of CLOCK_MONOTONIC ns (the server info says 1e9 ticks/s).
                    mid_exposure_ticks: s.exposure_ns,
                    data_received_ticks: s.publish_ns,
                    transmit_ticks: now_ns(),
                    ..Default::default()
                };
                server.send_frame(&frame)?;
                Ok(())
            }
        }
    }
}

/// `truepose tracker-sim`: observes the virtual robot's true marker pose, adds noise by distance,
/// latency and dropouts, and publishes tracker samples with their exposure time.
pub fn run(args: &TrackerSimArgs) -> Result<String> {
    pin(args.cpu)?;
    let stop = stop_flag()?;
    let spec = args.truth.load()?;
    let rate_hz = args.rate_hz.unwrap_or(spec.tracker.rate_hz);
    if !(rate_hz > 0.0 && rate_hz <= 1000.0) {
        bail!("--rate-hz {rate_hz}: 0 < rate ≤ 1000");
    }
    let latency_ms = args.latency_ms.unwrap_or(spec.tracker.latency_ms);
    let dropout = args.dropout.unwrap_or(spec.tracker.dropout);
    let mut tracker = spec.tracker.clone();
    if let Some(s) = args.orientation_sigma_deg {
        tracker.noise.orientation_sigma_deg = s;
    }
    if let Some(v) = args.clock_offset_ms {
        tracker.clock.offset_ms = v;
    }
    if let Some(v) = args.clock_drift_ppm {
        tracker.clock.drift_ppm = v;
    }
    for (flag, v, max) in [
        ("--latency-ms", latency_ms, 1000.0),
        ("--dropout", dropout, 1.0),
        ("--orientation-sigma-deg", tracker.noise.orientation_sigma_deg, 10.0),
    ] {
        if !(0.0..=max).contains(&v) {
            bail!("{flag} {v}: 0 ≤ value ≤ {max}");
        }
    }
    if !(tracker.clock.offset_ms.abs() <= 1000.0 && tracker.clock.drift_ppm.abs() <= 1e4) {
        bail!(
            "--clock-offset-ms {} / --clock-drift-ppm {}: within ±1000 ms and ±10000 ppm",
            tracker.clock.offset_ms,
            tracker.clock.drift_ppm
        );
    }
    let natnet = args.natnet.then(|| NatNetServe {
        addr: args.natnet_addr,
        version: args.natnet_version,
        multicast: crate::args::multicast(args.multicast, args.iface),
    });
    let bus = Bus::new(&args.bus.domain, "tracker-sim")?;
    let truth = bus.subscriber::<GroundTruth>(Service::Truth)?;
    // The controller's status: the trigger of the target-indexed fault injections.
    let status = bus.subscriber::<truepose_bus::ControllerStatus>(Service::Status)?;
    let mut at_target: Option<u32> = None;
    let mut injected = 0u32;
    let mut out = match &natnet {
        None => TrackerOut::Bus(bus.publisher::<TrackerSample>(Service::Tracker)?),
        Some(n) => {
            let m = spec.cell.natnet.ok_or_else(|| anyhow!("{}: the cell has no [natnet] table", spec.origin))?;
            let server = truepose_natnet::Server::bind(n.addr, n.version, 1_000_000_000, n.multicast)
                .with_context(|| format!("tracker-sim --natnet: bind {}", n.addr))?;
            TrackerOut::NatNet {
                server,
                natnet_from_tracker: m.tracker_from_natnet().inverse(),
                rigid_body_id: m.rigid_body_id,
            }
        }
    };
    let t0 = now_ns();
    let f = tracker.field.spec();
    eprintln!(
        "tracker-sim: {} (preset {}) on domain `{}` at {rate_hz} Hz, latency {latency_ms} ms (+ up to {} ms), dropout {dropout}, field {} mm / {}°, clock {:+} ms at {t0} ns drifting {:+} ppm{}",
        spec.origin,
        spec.preset,
        args.bus.domain,
        tracker.latency_jitter_ms,
        f.rms_mm,
        f.rms_deg,
        tracker.clock.offset_ms,
        tracker.clock.drift_ppm,
        natnet.as_ref().map_or(String::new(), |n| format!(", NatNet on {}", n.addr))
    );
    let mut rng = truepose_sim::rng(args.seed);
    let period = (1e9 / rate_hz) as u64;
    let latency = (latency_ms * 1e6) as u64;
    let jitter_ns = tracker.latency_jitter_ms * 1e6;
    let mut ring: VecDeque<GroundTruth> = VecDeque::with_capacity(RING);
    let mut dropped = 0u64;
    let mut deadline = t0;
    let (mut seq, mut frozen, mut burst) = (0u64, None::<TrackerSample>, 0u32);
    let mut last_exposure = 0u64;
    // Exposures taken and not yet published: waiting for the robot's state of their instant.
    let mut waiting: VecDeque<u64> = VecDeque::with_capacity(WAITING);
    while !stop.load(Ordering::Relaxed) && within(args.duration_s, t0) {
        deadline += period;
        sleep_until(deadline);
        take_truth(&truth, &mut ring)?;
        while let Some(st) = status.try_recv()? {
            at_target = Some(st.target_index);
        }
        let reached = |t: Option<u32>| t.is_some_and(|t| at_target.is_some_and(|a| a >= t));
        let elapsed = elapsed_s(t0);
        if let Some(f) = frozen {
            out.send(&TrackerSample { publish_ns: now_ns(), ..f })?;
            continue;
        }
        // The exposure happened `latency` (and some jitter) ago.
        let jitter = if jitter_ns > 0.0 { rng.random_range(0.0..jitter_ns) as u64 } else { 0 };
        if waiting.len() == WAITING {
            waiting.pop_front();
            seq += 1; // a frame lost: its number is skipped, as for a dropped one
            dropped += 1;
        }
        waiting.push_back(now_ns().saturating_sub(latency + jitter));
        while let Some(&exposure) = waiting.front() {
            // The marker at the exposure itself: the truth interpolated between the robot's states
            // around it (a camera's exposure falls between two robot cycles). A robot whose state of
            // that instant has not come yet (its process descheduled) is waited for: the picture is
            // published late, as a real camera's would be, and shows the marker where it was — not
            // where the last state put it. A robot silent for longer stands still (stopped or gone):
            // its last state then.
            let newest = ring.back().map_or(0, |g| g.stamp_ns);
            if newest < exposure && exposure - newest <= WAIT_FOR_TRUTH_NS {
                // Waited for within this period (until the next one it would add a whole period:
                // 25 ms at 40 Hz).
                if now_ns().saturating_add(300_000) < deadline.saturating_add(period) {
                    std::thread::sleep(std::time::Duration::from_micros(200));
                    take_truth(&truth, &mut ring)?;
                    continue;
                }
                break;
            }
            waiting.pop_front();
            let Some(g) = truth_at(&ring, exposure) else { continue };
            seq += 1;
            if tracker.frame_drop > 0.0 && rng.random_bool(tracker.frame_drop.clamp(0.0, 1.0)) {
                dropped += 1; // a frame lost on the way: its number is skipped
                continue;
            }
            let [w, x, y, z] = g.marker_quaternion;
            let true_r = UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z));
            // Seen through the field with noise by distance and angle; occluded when facing away.
            let seen = tracker.observe(&Vector3::from(g.marker_mm), &true_r, &mut rng);
            let valid = !rng.random_bool(dropout) && seen.is_some();
            let (mut pos, noisy) = seen.unwrap_or((Vector3::from(g.marker_mm), true_r));
            if (args.outlier_at_s.is_some_and(|t| elapsed >= t) || reached(args.outlier_at_target))
                && burst < args.outlier_count
            {
                pos.x += args.outlier_mm;
                burst += 1;
            }
            let mut sample = TrackerSample {
                seq,
                // Stamped by the tracker's own clock.
                exposure_ns: tracker.clock.stamp(g.stamp_ns, t0).max(last_exposure + 1),
                publish_ns: now_ns(),
                position_mm: pos.into(),
                quaternion: [noisy.w, noisy.i, noisy.j, noisy.k],
                valid: u32::from(valid),
                reserved: 0,
            };
            // Exposures increase (two samples may share a robot state); an injected one stays apart.
            last_exposure = last_exposure.max(sample.exposure_ns);
            if let Some(kind) = &args.inject
                && reached(Some(args.inject_at_target))
                && injected < args.inject_count
            {
                injected += 1;
                sample.valid = 1;
                match kind.as_str() {
                    "nan" => sample.position_mm[1] = f64::NAN,
                    "inf" => sample.position_mm[2] = f64::INFINITY,
                    "zero-quat" => sample.quaternion = [0.0; 4],
                    _ => sample.exposure_ns = now_ns() + 1_000_000_000, // "future": a second ahead
                }
            }
            out.send(&sample)?;
            // A frozen tracker repeats its last good frame (an occluded one would be refused as
            // such, not as the repeat it is).
            if (args.freeze_after_s.is_some_and(|t| elapsed >= t) || reached(args.freeze_at_target))
                && sample.valid == 1
            {
                frozen = Some(sample);
                break;
            }
        }
    }
    Ok(format!(
        "tracker-sim: stopped after {seq} samples ({dropped} frames dropped, {injected} corrupt samples injected); clock {:+} ms at {t0} ns drifting {:+} ppm\n",
        tracker.clock.offset_ms, tracker.clock.drift_ppm
    ))
}

/// Moves the robot's true states that arrived into `ring` (the oldest dropped beyond [`RING`]).
fn take_truth(truth: &truepose_bus::Subscriber<GroundTruth>, ring: &mut VecDeque<GroundTruth>) -> Result<()> {
    while let Some(g) = truth.try_recv()? {
        if ring.len() == RING {
            ring.pop_front();
        }
        ring.push_back(g);
    }
    Ok(())
}

/// The true marker at `t`: interpolated (position linearly, orientation by slerp) between the two
/// states around it, or the nearest state when `t` lies outside the ring; stamped `t` when
/// interpolated, the state's own stamp otherwise.
fn truth_at(ring: &VecDeque<GroundTruth>, t: u64) -> Option<GroundTruth> {
    let after = ring.iter().position(|g| g.stamp_ns >= t);
    match after {
        Some(j) if j > 0 => {
            let (a, b) = (&ring[j - 1], &ring[j]);
            let w = (t - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns).max(1) as f64;
            let qa = UnitQuaternion::new_normalize(Quaternion::from(nalgebra::Vector4::new(
                a.marker_quaternion[1],
                a.marker_quaternion[2],
                a.marker_quaternion[3],
                a.marker_quaternion[0],
            )));
            let qb = UnitQuaternion::new_normalize(Quaternion::from(nalgebra::Vector4::new(
                b.marker_quaternion[1],
                b.marker_quaternion[2],
                b.marker_quaternion[3],
                b.marker_quaternion[0],
            )));
            let q = qa.try_slerp(&qb, w, 1e-9).unwrap_or(qb);
            Some(GroundTruth {
                stamp_ns: t,
                marker_mm: std::array::from_fn(|k| a.marker_mm[k] + (b.marker_mm[k] - a.marker_mm[k]) * w),
                marker_quaternion: [q.w, q.i, q.j, q.k],
                ..*b
            })
        }
        _ => ring.iter().min_by_key(|g| g.stamp_ns.abs_diff(t)).copied(),
    }
}
