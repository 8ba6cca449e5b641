//! `truepose tracker-bridge`: an OptiTrack NatNet stream onto the bus — the marker's rigid body
//! as tracker samples in the cell's tracker frame.
//!
//! A new tracker protocol is one more module like this one: read the protocol's frames (a crate
//! beside `truepose-natnet`), convert each to a `TrackerSample` in the cell's tracker frame (mm,
//! exposure on this host's CLOCK_MONOTONIC), publish on `Service::Tracker`.

use crate::args::BusOptions;
use crate::inputs::{pose_from_wxyz, wxyz_of};
use crate::process::{stop_flag, within};
use anyhow::{Context, Result, anyhow};
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use truepose_bus::validate::{self, SampleReject};
use truepose_bus::{Bus, Service, TrackerSample, now_ns};

/// Read the marker from an OptiTrack NatNet stream and publish it on the bus as tracker samples.
#[derive(clap::Args, Debug, Clone)]
pub struct TrackerBridgeArgs {
    #[command(flatten)]
    pub bus: BusOptions,
    /// The NatNet server: HOST[:PORT] of its command socket (Motive: port 1510).
    #[arg(long, value_parser = crate::args::natnet_addr)]
    pub natnet: SocketAddr,
    /// Receive from a multicast group GROUP:PORT (e.g. 239.255.42.99:1511) instead of unicast.
    #[arg(long, value_parser = crate::args::multicast_group)]
    pub multicast: Option<SocketAddrV4>,
    /// Interface address for multicast.
    #[arg(long, default_value = "127.0.0.1")]
    pub iface: Ipv4Addr,
    /// Cell file whose [natnet] table maps the stream (rigid body id, frame); the demo cell when absent.
    #[arg(long)]
    pub cell: Option<PathBuf>,
    /// Stop after this many seconds (0: on SIGINT/SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    pub duration_s: f64,
}

/// `truepose tracker-bridge`: reads the marker's rigid body from a NatNet stream and publishes it
/// on the bus as tracker samples in the cell's tracker frame (mm), with the exposure time on this
/// host's monotonic clock (arrival minus the server's own exposure-to-transmit latency).
pub fn run(args: &TrackerBridgeArgs) -> Result<String> {
    let stop = stop_flag()?;
    let (cell, origin) = crate::inputs::cell_or_default(args.cell.as_deref())?;
    let m = cell.natnet.ok_or_else(|| anyhow!("{origin}: no [natnet] table (rigid_body_id, tracker_from_natnet)"))?;
    let tracker_from_natnet = m.tracker_from_natnet();
    let transport = match crate::args::multicast(args.multicast, args.iface) {
        None => truepose_natnet::Transport::Unicast,
        Some((group, port, iface)) => truepose_natnet::Transport::Multicast { group, port, iface },
    };
    let mut client = truepose_natnet::Client::connect(args.natnet, transport, std::time::Duration::from_secs(5))
        .with_context(|| format!("tracker-bridge: NatNet server {}", args.natnet))?;
    let freq = client.info().clock_frequency;
    let bus = Bus::new(&args.bus.domain, "tracker-bridge")?;
    let out = bus.publisher::<TrackerSample>(Service::Tracker)?;
    let t0 = now_ns();
    let (mut published, mut missing) = (0u64, 0u64);
    let (mut last_exposure, mut refused) = (0u64, [0u64; 7]);
    // Fresh by the server's own frame number and exposure clock, not by arrival.
    let mut order = validate::SourceOrder::default();
    eprintln!(
        "tracker-bridge: NatNet {} ({}), rigid body {} -> domain `{}`; frames only from {}",
        args.natnet,
        if args.multicast.is_some() { "multicast" } else { "unicast" },
        m.rigid_body_id,
        args.bus.domain,
        args.natnet.ip()
    );
    while !stop.load(Ordering::Relaxed) && within(args.duration_s, t0) {
        let f = match client.recv_frame(std::time::Duration::from_millis(200)) {
            Ok(f) => f,
            Err(truepose_natnet::ClientError::Timeout(_)) => continue,
            Err(e) => return Err(e.into()),
        };
        let arrived = now_ns();
        if !order.accept(u64::from(f.frame_number as u32), f.mid_exposure_ticks) {
            continue;
        }
        let Some(rb) = f.rigid_bodies.iter().find(|b| b.id == m.rigid_body_id) else {
            missing += 1;
            continue;
        };
        let latency_ns = if freq > 0 && f.transmit_ticks >= f.mid_exposure_ticks {
            ((f.transmit_ticks - f.mid_exposure_ticks) as f64 * 1e9 / freq as f64) as u64
        } else {
            0
        };
        let [qx, qy, qz, qw] = rb.quaternion_xyzw.map(f64::from);
        // The frame as it came, in the NatNet frame (mm): validated before anything is made of it
        // (a zero or non-unit quaternion is never normalised into a pose).
        let raw = TrackerSample {
            seq: f.frame_number as u64,
            exposure_ns: arrived.saturating_sub(latency_ns),
            publish_ns: arrived,
            position_mm: rb.position_m.map(|v| f64::from(v) * 1000.0),
            quaternion: [qw, qx, qy, qz],
            valid: u32::from(rb.tracking_valid()),
            reserved: 0,
        };
        let sample = match validate::tracker_sample(&raw, arrived, last_exposure, u64::MAX, 0) {
            Ok(()) => {
                last_exposure = raw.exposure_ns;
                let pose = tracker_from_natnet * pose_from_wxyz(raw.position_mm, raw.quaternion);
                TrackerSample {
                    position_mm: pose.translation.vector.into(),
                    quaternion: wxyz_of(&pose),
                    publish_ns: now_ns(),
                    ..raw
                }
            }
            // Occluded: published as such (the controller counts it), with no pose in it.
            Err(SampleReject::Occluded) => TrackerSample {
                position_mm: [0.0; 3],
                quaternion: [1.0, 0.0, 0.0, 0.0],
                valid: 0,
                publish_ns: now_ns(),
                ..raw
            },
            Err(why) => {
                refused[why.index()] += 1;
                continue;
            }
        };
        out.send(sample)?;
        published += 1;
    }
    let refused: Vec<String> = SampleReject::ALL
        .iter()
        .filter(|w| refused[w.index()] > 0)
        .map(|w| format!("{} {}", w.name(), refused[w.index()]))
        .collect();
    Ok(format!(
        "tracker-bridge: {published} samples published, {missing} frames without rigid body {}, {} malformed packets skipped, {} packets from other sockets than the server's {} dropped, {} frames refused as repeated or replayed (frame number or exposure not advancing; {} restarts of the server's counters followed), frames refused: {}\n",
        m.rigid_body_id,
        client.malformed,
        client.foreign,
        client.data_source().map_or_else(|| args.natnet.ip().to_string(), |d| d.to_string()),
        order.refused,
        order.restarts,
        if refused.is_empty() { "none".to_owned() } else { refused.join(", ") }
    ))
}
