//! Golden bytes for NatNet 3.x and 4.x frames and server info, decoding past every other data
//! block, round trips, fuzzing (random and truncated packets: typed errors, no panic), and
//! unicast and multicast on loopback.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use proptest::prelude::*;
use std::time::Duration;
use truepose_natnet::codec::{decode, decode_frame, encode_frame};
use truepose_natnet::{Client, Frame, Message, RigidBody, Server, ServerInfo, Transport};

fn le32(v: i32) -> [u8; 4] {
    v.to_le_bytes()
}

fn rb_bytes(id: i32, p: [f32; 3], q: [f32; 4], err: f32, params: i16) -> Vec<u8> {
    let mut v = le32(id).to_vec();
    for x in p.iter().chain(&q).chain(std::iter::once(&err)) {
        v.extend_from_slice(&x.to_le_bytes());
    }
    v.extend_from_slice(&params.to_le_bytes());
    v
}

fn suffix(sized: bool) -> Vec<u8> {
    let mut v = Vec::new();
    v.extend_from_slice(&0u32.to_le_bytes());
    v.extend_from_slice(&0u32.to_le_bytes());
    v.extend_from_slice(&1.25f64.to_le_bytes());
    for t in [100u64, 200, 300] {
        v.extend_from_slice(&t.to_le_bytes());
    }
    if sized {
        v.extend_from_slice(&[0; 8]);
    }
    v.extend_from_slice(&0i16.to_le_bytes());
    v.extend_from_slice(&le32(0));
    v
}

fn sample_frame() -> Frame {
    Frame {
        frame_number: 7,
        rigid_bodies: vec![RigidBody {
            id: 1,
            position_m: [1.0, 2.0, 3.0],
            quaternion_xyzw: [0.0, 0.0, 0.0, 1.0],
            mean_error_m: 0.0005,
            params: 1,
        }],
        timecode: (0, 0),
        timestamp_s: 1.25,
        mid_exposure_ticks: 100,
        data_received_ticks: 200,
        transmit_ticks: 300,
        precision: (0, 0),
        params: 0,
    }
}

#[test]
fn golden_frame_3_1() {
    let mut g = le32(7).to_vec();
    g.extend_from_slice(&le32(0)); // marker sets
    g.extend_from_slice(&le32(0)); // unlabeled
    g.extend_from_slice(&le32(1)); // rigid bodies
    g.extend(rb_bytes(1, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0], 0.0005, 1));
    for _ in 0..4 {
        g.extend_from_slice(&le32(0)); // skeletons, labeled markers, force plates, devices
    }
    g.extend(suffix(false));
    assert_eq!(g.len(), 78 + 38);
    assert_eq!(encode_frame(&sample_frame(), 3, 1), g);
    // 3.0 frames have the same layout.
    assert_eq!(encode_frame(&sample_frame(), 3, 0), g);
    assert_eq!(decode_frame(&g, 3, 0).unwrap(), sample_frame());
    let f = decode_frame(&g, 3, 1).unwrap();
    assert_eq!(f, sample_frame());
    assert!(f.rigid_bodies[0].tracking_valid());
    // Wrapped in a message: id 7, payload size.
    let m = Message::Frame(g.clone()).to_bytes();
    assert_eq!(&m[..4], &[7, 0, 116, 0]);
}

#[test]
fn golden_frame_4_1() {
    let mut g = le32(7).to_vec();
    g.extend(le32(0).iter().chain(&le32(0))); // marker sets + bytes
    g.extend(le32(0).iter().chain(&le32(0))); // unlabeled + bytes
    g.extend(le32(1).iter().chain(&le32(38)));
    g.extend(rb_bytes(1, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0], 0.0005, 1));
    for _ in 0..5 {
        g.extend(le32(0).iter().chain(&le32(0))); // skeletons, assets, labeled, plates, devices
    }
    g.extend(suffix(true));
    assert_eq!(g.len(), 122 + 38);
    assert_eq!(encode_frame(&sample_frame(), 4, 1), g);
    assert_eq!(decode_frame(&g, 4, 1).unwrap(), sample_frame());
    // 4.2 frames have the 4.1 layout (4.2 changed only the data descriptions).
    assert_eq!(encode_frame(&sample_frame(), 4, 2), g);
    assert_eq!(decode_frame(&g, 4, 2).unwrap(), sample_frame());
    // 4.0 has no block sizes: the 3.x layout.
    assert_eq!(encode_frame(&sample_frame(), 4, 0), encode_frame(&sample_frame(), 3, 1));
}

#[test]
fn every_other_block_is_walked_in_3_x_and_skipped_by_size_in_4_1() {
    // 3.x: a marker set with 2 markers, 1 unlabeled marker, the rigid body, a skeleton with one
    // bone, 2 labeled markers, a force plate with 2 channels, no devices.
    let mut g = le32(9).to_vec();
    g.extend(le32(1));
    g.extend(b"set\0");
    g.extend(le32(2));
    g.extend([0u8; 24]);
    g.extend(le32(1));
    g.extend([0u8; 12]);
    g.extend(le32(1));
    g.extend(rb_bytes(
        3,
        [0.5, -0.5, 2.0],
        [0.0, std::f32::consts::FRAC_1_SQRT_2, 0.0, std::f32::consts::FRAC_1_SQRT_2],
        0.0001,
        1,
    ));
    g.extend(le32(1));
    g.extend(le32(42));
    g.extend(le32(1));
    g.extend(rb_bytes(0x0001_0002, [9.0; 3], [0.0, 0.0, 0.0, 1.0], 0.0, 1));
    g.extend(le32(2));
    g.extend([0u8; 52]);
    g.extend(le32(1));
    g.extend(le32(5));
    g.extend(le32(2));
    g.extend(le32(1));
    g.extend([0u8; 4]);
    g.extend(le32(2));
    g.extend([0u8; 8]);
    g.extend(le32(0));
    g.extend(suffix(false));
    let f = decode_frame(&g, 3, 1).unwrap();
    assert_eq!(f.frame_number, 9);
    assert_eq!(f.rigid_bodies.len(), 1);
    assert_eq!(f.rigid_bodies[0].id, 3);
    assert_eq!(f.mid_exposure_ticks, 100);
    // 4.1: the same blocks, each with its byte size.
    let mut g = le32(9).to_vec();
    let block = |g: &mut Vec<u8>, count: i32, body: &[u8]| {
        g.extend(le32(count));
        g.extend(le32(body.len() as i32));
        g.extend_from_slice(body);
    };
    block(&mut g, 1, &[b"set\0".as_slice(), &le32(2), &[0u8; 24]].concat());
    block(&mut g, 1, &[0u8; 12]);
    block(&mut g, 1, &rb_bytes(3, [0.5, -0.5, 2.0], [0.0, 0.0, 0.0, 1.0], 0.0, 0));
    block(&mut g, 1, &[le32(42).as_slice(), &le32(0)].concat());
    block(&mut g, 1, &[0u8; 40]); // an asset, opaque
    block(&mut g, 2, &[0u8; 52]);
    block(&mut g, 0, &[]);
    block(&mut g, 0, &[]);
    g.extend(suffix(true));
    let f = decode_frame(&g, 4, 1).unwrap();
    assert_eq!(f.rigid_bodies[0].id, 3);
    assert!(!f.rigid_bodies[0].tracking_valid());
    assert!(decode_frame(&g, 2, 9).is_err(), "2.x is refused, not misread");
}

#[test]
fn golden_server_info_and_commands() {
    let info = ServerInfo {
        app_name: "Motive".into(),
        app_version: [3, 0, 1, 0],
        natnet_version: [4, 1, 0, 0],
        clock_frequency: 1_000_000_000,
        data_port: 1511,
        multicast: true,
        multicast_group: [239, 255, 42, 99],
    };
    let b = Message::ServerInfo(info.clone()).to_bytes();
    assert_eq!(&b[..4], &[1, 0, 23, 1]); // id 1, 279 bytes
    assert_eq!(&b[4..10], b"Motive");
    assert_eq!(&b[4 + 260..4 + 264], &[4, 1, 0, 0]);
    assert_eq!(&b[4 + 272..4 + 279], &[0xe7, 0x05, 1, 239, 255, 42, 99]);
    assert_eq!(decode(&b).unwrap(), Message::ServerInfo(info));
    assert_eq!(Message::KeepAlive.to_bytes(), [10, 0, 0, 0]);
    assert_eq!(decode(&[0, 0, 5, 0, b'P', b'i', b'n', b'g', 0]).unwrap(), Message::Connect(b"Ping\0".to_vec()));
    assert_eq!(Message::Request("TimelinePlay".into()).to_bytes()[..4], [2, 0, 13, 0]);
    // A pre-3.0 server info (264 bytes) still decodes.
    let mut old = vec![1, 0, 8, 1];
    old.extend_from_slice(&b[4..4 + 264]);
    assert!(matches!(decode(&old).unwrap(), Message::ServerInfo(_)));
}

proptest! {
    #[test]
    fn frames_round_trip(
        n in 0usize..8,
        fnum in any::<i32>(),
        xs in prop::collection::vec((any::<i32>(), prop::array::uniform3(-10f32..10.0), prop::array::uniform4(-1f32..1.0), 0f32..0.01, any::<i16>()), 8),
        ticks in any::<(u64, u64, u64)>(),
        v in prop_oneof![Just((3u8, 0u8)), Just((3, 1)), Just((4, 0)), Just((4, 1)), Just((4, 2))],
    ) {
        let f = Frame {
            frame_number: fnum,
            rigid_bodies: xs[..n].iter().map(|&(id, p, q, e, params)| RigidBody { id, position_m: p, quaternion_xyzw: q, mean_error_m: e, params }).collect(),
            timecode: (1, 2),
            timestamp_s: 3.5,
            mid_exposure_ticks: ticks.0,
            data_received_ticks: ticks.1,
            transmit_ticks: ticks.2,
            precision: if v.0 == 4 && v.1 >= 1 { (5, 6) } else { (0, 0) },
            params: 3,
        };
        let bytes = Message::Frame(encode_frame(&f, v.0, v.1)).to_bytes();
        let Message::Frame(p) = decode(&bytes).unwrap() else { panic!() };
        prop_assert_eq!(decode_frame(&p, v.0, v.1).unwrap(), f);
    }

    #[test]
    fn random_packets_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let _ = decode(&bytes);
        for (ma, mi) in [(3u8, 0u8), (3, 1), (4, 0), (4, 1), (4, 2), (2, 9), (5, 0)] {
            let _ = decode_frame(&bytes, ma, mi);
        }
    }

    #[test]
    fn truncated_frames_are_typed_errors(cut in 0usize..160) {
        for (ma, mi) in [(3u8, 1u8), (4, 1)] {
            let p = encode_frame(&sample_frame(), ma, mi);
            // The last 4 bytes are the end-of-data tag, which decoders ignore.
            let cut = cut.min(p.len() - 5);
            prop_assert!(decode_frame(&p[..cut], ma, mi).is_err());
            let m = Message::Frame(p.clone()).to_bytes();
            prop_assert!(decode(&m[..cut.min(m.len() - 1)]).is_err());
        }
    }
}

fn serve(server: &mut Server, frames: usize) {
    for i in 0..frames {
        server.poll().unwrap();
        let mut f = sample_frame();
        f.frame_number = i as i32;
        server.send_frame(&f).unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn unicast_on_loopback() {
    for version in [[3, 1, 0, 0], [4, 1, 0, 0]] {
        let mut server = Server::bind("127.0.0.1:0".parse().unwrap(), version, 1_000_000_000, None).unwrap();
        let addr = server.local_addr().unwrap();
        let h = std::thread::spawn(move || {
            let mut c = Client::connect(addr, Transport::Unicast, Duration::from_secs(2)).unwrap();
            assert_eq!(c.info().natnet_version, version);
            let f = c.recv_frame(Duration::from_secs(2)).unwrap();
            assert_eq!(f.rigid_bodies[0].position_m, [1.0, 2.0, 3.0]);
            let g = c.recv_frame(Duration::from_secs(2)).unwrap();
            assert!(g.frame_number > f.frame_number);
        });
        // Answer the connect, then stream.
        let t = std::time::Instant::now();
        while !h.is_finished() && t.elapsed() < Duration::from_secs(4) {
            serve(&mut server, 10);
        }
        h.join().unwrap();
    }
}

/// Frames from another address than the server's are dropped and counted, never returned —
/// even with fresh, plausible contents (a replay from another local address).
#[test]
fn frames_from_another_address_are_dropped_and_counted() {
    let mut server = Server::bind("127.0.0.1:0".parse().unwrap(), [4, 1, 0, 0], 1_000_000_000, None).unwrap();
    let addr = server.local_addr().unwrap();
    let h = std::thread::spawn(move || {
        let mut c = Client::connect(addr, Transport::Unicast, Duration::from_secs(2)).unwrap();
        let me = c.local_addr().unwrap();
        let forger = std::net::UdpSocket::bind("127.0.0.2:0").unwrap();
        let mut forged = sample_frame();
        forged.frame_number = 999_999;
        let bytes = Message::Frame(encode_frame(&forged, 4, 1)).to_bytes();
        for _ in 0..20 {
            forger.send_to(&bytes, ("127.0.0.1", me.port())).unwrap();
        }
        let mut got = Vec::new();
        // Read the server's frames until every forged packet has been seen (and dropped).
        while c.foreign < 20 && got.len() < 400 {
            got.push(c.recv_frame(Duration::from_secs(2)).unwrap().frame_number);
        }
        assert!(got.iter().all(|n| *n != 999_999), "a forged frame came through: {got:?}");
        assert_eq!(c.foreign, 20, "every forged packet counted");
    });
    let t = std::time::Instant::now();
    while !h.is_finished() && t.elapsed() < Duration::from_secs(4) {
        serve(&mut server, 10);
    }
    h.join().unwrap();
}

#[test]
fn multicast_on_loopback() {
    let lo = std::net::Ipv4Addr::LOCALHOST;
    let group = std::net::Ipv4Addr::new(239, 255, 42, 99);
    let port = 20000 + (std::process::id() % 20000) as u16;
    let mut server =
        Server::bind("127.0.0.1:0".parse().unwrap(), [4, 1, 0, 0], 1_000_000_000, Some((group, port, lo))).unwrap();
    let addr = server.local_addr().unwrap();
    let h = std::thread::spawn(move || {
        let mut c =
            Client::connect(addr, Transport::Multicast { group, port, iface: lo }, Duration::from_secs(2)).unwrap();
        assert!(c.info().multicast);
        let f = c.recv_frame(Duration::from_secs(2)).unwrap();
        assert_eq!(f.rigid_bodies.len(), 1);
    });
    let t = std::time::Instant::now();
    while !h.is_finished() && t.elapsed() < Duration::from_secs(4) {
        serve(&mut server, 10);
    }
    h.join().unwrap();
}
