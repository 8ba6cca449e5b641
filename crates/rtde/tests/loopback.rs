//! Client against the virtual controller's RTDE side over loopback TCP: handshake, streaming at
//! the controller's rate without a lost cycle, inputs written, refusals typed, dashboard replies.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use truepose_rtde::server::Controller;
use truepose_rtde::{Client, ClientError, Value, dashboard};

/// A controller on an ephemeral port, cycled at its rate by a thread until `stop`.
fn controller(version: [u32; 4]) -> (Arc<Controller>, String, Arc<AtomicBool>) {
    let ctl = Controller::new(version);
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap().to_string();
    let c = ctl.clone();
    std::thread::spawn(move || c.serve(l));
    let stop = Arc::new(AtomicBool::new(false));
    let (c, s) = (ctl.clone(), stop.clone());
    std::thread::spawn(move || {
        let period = Duration::from_secs_f64(1.0 / c.rate_hz());
        let t0 = std::time::Instant::now();
        let mut k = 0u64;
        while !s.load(Ordering::Relaxed) {
            k += 1;
            let next = t0 + period * k as u32;
            if let Some(d) = next.checked_duration_since(std::time::Instant::now()) {
                std::thread::sleep(d);
            }
            c.cycle(|f| {
                f.set("timestamp", Value::Double(k as f64 / c.rate_hz()));
                let r = f.f64("input_double_register_24");
                f.set("actual_q", Value::Vector6d([r, 0.0, 0.0, 0.0, 0.0, k as f64]));
            });
        }
    });
    (ctl, addr, stop)
}

#[test]
fn stream_inputs_and_refusals() {
    let (_ctl, addr, stop) = controller([5, 11, 1, 108318]);
    let mut c = Client::connect(&addr, Duration::from_secs(2)).unwrap();
    assert_eq!(c.controller_version(), [5, 11, 1, 108318]);
    assert_eq!(c.max_frequency(), 500.0);
    let out = c.setup_outputs(500.0, &["timestamp", "actual_q", "robot_mode", "runtime_state"]).unwrap();
    assert_eq!(out.types.len(), 4);
    let inp = c.setup_inputs(&["input_double_register_24", "input_int_register_24"]).unwrap();
    assert_eq!(inp.id, 1);
    // Unknown names and owned inputs are refused, with the names.
    match c.setup_inputs(&["no_such_input"]) {
        Err(ClientError::NotFound(n)) => assert_eq!(n, ["no_such_input"]),
        other => panic!("{other:?}"),
    }
    let mut other = Client::connect(&addr, Duration::from_secs(2)).unwrap();
    match other.setup_inputs(&["input_int_register_24"]) {
        Err(ClientError::InUse(n)) => assert_eq!(n, ["input_int_register_24"]),
        x => panic!("{x:?}"),
    }
    match other.setup_outputs(500.0, &["actual_q", "bogus"]) {
        Err(ClientError::NotFound(n)) => assert_eq!(n, ["bogus"]),
        x => panic!("{x:?}"),
    }
    c.start().unwrap();
    c.send_inputs(&inp, &[Value::Double(0.75), Value::Int32(1)]).unwrap();
    let mut v = Vec::new();
    let mut last = None;
    let mut seen_input = false;
    for _ in 0..500 {
        c.recv_data(&mut v).unwrap();
        let q = v[1].as_vector6().unwrap();
        if let Some(l) = last {
            assert_eq!(q[5], l + 1.0, "a cycle was lost");
        }
        last = Some(q[5]);
        seen_input |= q[0] == 0.75;
    }
    assert!(seen_input, "the input register should reach the controller");
    c.pause().unwrap();
    stop.store(true, Ordering::Relaxed);
}

#[test]
fn a_cb3_streams_at_most_125_hz() {
    let (_ctl, addr, stop) = controller([3, 15, 7, 0]);
    let mut c = Client::connect(&addr, Duration::from_secs(2)).unwrap();
    assert_eq!(c.max_frequency(), 125.0);
    assert!(c.setup_outputs(500.0, &["timestamp"]).is_err());
    c.setup_outputs(125.0, &["timestamp"]).unwrap();
    c.start().unwrap();
    let mut v = Vec::new();
    let t = std::time::Instant::now();
    for _ in 0..63 {
        c.recv_data(&mut v).unwrap();
    }
    let hz = 62.0 / t.elapsed().as_secs_f64();
    assert!(hz > 90.0 && hz < 160.0, "{hz} Hz");
    stop.store(true, Ordering::Relaxed);
}

#[test]
fn a_silent_controller_times_out_and_a_closed_one_says_so() {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    let h = std::thread::spawn(move || {
        let (s, _) = l.accept().unwrap();
        std::thread::sleep(Duration::from_millis(400));
        drop(s);
    });
    match Client::connect(addr, Duration::from_millis(200)) {
        Err(ClientError::Timeout(_)) => {}
        x => panic!("{x:?}"),
    }
    h.join().unwrap();
    // A controller that hangs up at once.
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    let h = std::thread::spawn(move || drop(l.accept().unwrap()));
    match Client::connect(addr, Duration::from_secs(2)) {
        Err(ClientError::Closed | ClientError::Io { .. }) => {}
        x => panic!("{x:?}"),
    }
    h.join().unwrap();
}

#[test]
fn dashboard_replies_like_a_controller() {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    let state = Arc::new(Mutex::new(dashboard::State::new("5.11.1.108318")));
    let stop = Arc::new(AtomicBool::new(false));
    let (s, st) = (state.clone(), stop.clone());
    std::thread::spawn(move || dashboard::serve(l, s, st));
    let mut d = dashboard::Client::connect(addr, Duration::from_secs(2)).unwrap();
    assert_eq!(d.command("robotmode").unwrap(), "Robotmode: POWER_OFF");
    assert!(d.command("play").unwrap().starts_with("Failed"));
    d.power_up(Duration::from_secs(2)).unwrap();
    assert_eq!(d.command("load truepose.urp").unwrap(), "Loading program: truepose.urp");
    assert_eq!(d.command("play").unwrap(), "Starting program");
    assert_eq!(d.command("programState").unwrap(), "PLAYING truepose.urp");
    assert_eq!(d.command("running").unwrap(), "Program running: true");
    assert!(d.safety_normal().unwrap());
    assert_eq!(d.command("stop").unwrap(), "Stopped");
    assert!(d.command("PolyscopeVersion").unwrap().starts_with("URSoftware 5.11.1.108318"));
    assert!(state.lock().unwrap().play_requested);
    stop.store(true, Ordering::Relaxed);
}

/// A scripted controller: for each request read, writes the given replies (raw bytes).
fn scripted(replies: Vec<Vec<Vec<u8>>>) -> std::net::SocketAddr {
    use std::io::{Read, Write};
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    std::thread::spawn(move || {
        let (mut s, _) = l.accept().unwrap();
        let mut f = truepose_rtde::Framer::new();
        let mut buf = [0u8; 1024];
        for answer in replies {
            loop {
                if f.next_package().unwrap().is_some() {
                    break;
                }
                let n = s.read(&mut buf).unwrap();
                if n == 0 {
                    return;
                }
                f.push(&buf[..n]);
            }
            for a in answer {
                s.write_all(&a).unwrap();
            }
        }
        std::thread::sleep(Duration::from_millis(200));
    });
    addr
}

fn text(m: &str) -> Vec<u8> {
    truepose_rtde::Reply::Text { message: m.into(), source: "ctl".into(), level: truepose_rtde::codec::Level::Info }
        .to_bytes()
}

#[test]
fn a_refused_protocol_version_is_named() {
    let addr = scripted(vec![vec![truepose_rtde::Reply::ProtocolVersion(false).to_bytes()]]);
    match Client::connect(addr, Duration::from_secs(2)) {
        Err(ClientError::VersionRefused(2)) => {}
        x => panic!("{x:?}"),
    }
}

#[test]
fn text_messages_interleaved_anywhere_are_set_aside() {
    use truepose_rtde::Reply;
    let addr = scripted(vec![
        vec![text("booting"), Reply::ProtocolVersion(true).to_bytes(), text("ready")],
        vec![text("again"), Reply::UrcontrolVersion([3, 15, 7, 1]).to_bytes()],
    ]);
    let c = Client::connect(addr, Duration::from_secs(2)).unwrap();
    assert_eq!(c.controller_version(), [3, 15, 7, 1]);
    let m: Vec<&str> = c.messages().iter().map(|m| m.message()).collect();
    assert_eq!(m, ["booting", "ready", "again"]);
}
