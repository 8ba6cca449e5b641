//! The controller side of RTDE, for a simulator: a [`Controller`] holds the field table (outputs
//! the simulator sets, inputs clients write) and the sessions; [`Controller::serve`] accepts
//! clients on a listener; [`Controller::cycle`] is called once per control cycle by the simulator
//! and sends every started session its output package (every k-th cycle for a lower frequency), so
//! a client at the full rate gets every cycle.

use crate::codec::{self, Framer, Recipe, Reply, Request};
use crate::types::{Type, Value, input_type, output_type};
use std::collections::HashMap;
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

/// The field table: every output and input value by name (unset ones read as zero).
#[derive(Debug, Default)]
pub struct Fields {
    values: HashMap<String, Value>,
}

impl Fields {
    /// Sets a value.
    pub fn set(&mut self, name: &str, v: Value) {
        match self.values.get_mut(name) {
            Some(slot) => *slot = v,
            None => {
                self.values.insert(name.to_owned(), v);
            }
        }
    }

    /// A value, or the zero of `t` when never set.
    pub fn get(&self, name: &str, t: Type) -> Value {
        self.values.get(name).copied().filter(|v| v.kind() == t).unwrap_or_else(|| t.zero())
    }

    /// A double input or output (0 when never set).
    pub fn f64(&self, name: &str) -> f64 {
        self.get(name, Type::Double).as_f64().unwrap_or(0.0)
    }

    /// An INT32 input or output (0 when never set).
    pub fn i32(&self, name: &str) -> i32 {
        match self.get(name, Type::Int32) {
            Value::Int32(v) => v,
            _ => 0,
        }
    }
}

#[derive(Debug)]
struct Session {
    id: u64,
    stream: TcpStream,
    recipe: Option<Recipe>,
    every: u64,
    started: bool,
    counter: u64,
    /// The output package, rebuilt in place every cycle.
    buf: Vec<u8>,
}

/// A simulated controller's RTDE side.
#[derive(Debug)]
pub struct Controller {
    version: [u32; 4],
    max_hz: f64,
    fields: Mutex<Fields>,
    sessions: Mutex<Vec<Session>>,
    owners: Mutex<HashMap<String, u64>>,
    next_id: AtomicU64,
    stop: AtomicBool,
    /// Output packages sent, over all sessions.
    pub sent: AtomicU64,
    /// When the last input package arrived (ns since `epoch`; 0: never).
    last_input_ns: AtomicU64,
    epoch: std::time::Instant,
    /// Fault injection: a text message to every started session before each output package (a
    /// controller logging every cycle; the client must not allocate per message).
    text_every_cycle: AtomicBool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Controller {
    /// A controller of `version` (major, minor, bugfix, build): CB3 (major ≤ 3) outputs at most
    /// 125 Hz, e-Series 500 Hz; [`Controller::cycle`] must be called at that rate.
    pub fn new(version: [u32; 4]) -> Arc<Self> {
        Arc::new(Self {
            version,
            max_hz: if version[0] <= 3 { 125.0 } else { 500.0 },
            fields: Mutex::new(Fields::default()),
            sessions: Mutex::new(Vec::new()),
            owners: Mutex::new(HashMap::new()),
            next_id: AtomicU64::new(1),
            stop: AtomicBool::new(false),
            sent: AtomicU64::new(0),
            last_input_ns: AtomicU64::new(0),
            epoch: std::time::Instant::now(),
            text_every_cycle: AtomicBool::new(false),
        })
    }

    /// From now on (or no longer), every started session gets a text message before each output
    /// package: what a controller that logs every cycle sends.
    pub fn set_text_every_cycle(&self, on: bool) {
        self.text_every_cycle.store(on, Ordering::Relaxed);
    }

    /// The control rate (Hz).
    pub fn rate_hz(&self) -> f64 {
        self.max_hz
    }

    /// Time since the last input package from any client (`None`: never) — what a URScript
    /// `rtde_set_watchdog` watches.
    pub fn since_last_input(&self) -> Option<std::time::Duration> {
        match self.last_input_ns.load(Ordering::Relaxed) {
            0 => None,
            t => Some(self.epoch.elapsed().saturating_sub(std::time::Duration::from_nanos(t))),
        }
    }

    /// Closes every client's connection (the server keeps accepting new ones): what a network
    /// failure looks like to the clients.
    pub fn drop_clients(&self) {
        for s in lock(&self.sessions).iter() {
            let _ = s.stream.shutdown(std::net::Shutdown::Both);
        }
    }

    /// Stops [`Controller::serve`] loops and sessions.
    pub fn shutdown(&self) {
        self.stop.store(true, Ordering::Relaxed);
        for s in lock(&self.sessions).iter() {
            let _ = s.stream.shutdown(std::net::Shutdown::Both);
        }
    }

    /// One control cycle: `update` reads inputs and sets outputs, then every started session gets
    /// its output package. A session whose socket fails is dropped (and its inputs released).
    pub fn cycle(&self, update: impl FnOnce(&mut Fields)) {
        let mut fields = lock(&self.fields);
        update(&mut fields);
        let mut sessions = lock(&self.sessions);
        let mut dead = Vec::new();
        for s in sessions.iter_mut().filter(|s| s.started) {
            s.counter += 1;
            let Session { recipe: Some(r), buf, stream, id, counter, every, .. } = s else { continue };
            if (*counter - 1) % *every != 0 {
                continue;
            }
            buf.clear();
            if self.text_every_cycle.load(Ordering::Relaxed) {
                let text = Reply::Text {
                    message: format!("cycle {counter}: joint temperatures nominal"),
                    source: "truepose-sim".to_owned(),
                    level: codec::Level::Info,
                };
                text.encode(buf);
            }
            codec::encode_data_with(r.id, buf, |out| {
                for (n, t) in r.names.iter().zip(&r.types) {
                    fields.get(n, *t).encode(out);
                }
            });
            if stream.write_all(buf).is_err() {
                dead.push(*id);
            } else {
                self.sent.fetch_add(1, Ordering::Relaxed);
            }
        }
        drop(fields);
        if !dead.is_empty() {
            sessions.retain(|s| !dead.contains(&s.id));
            lock(&self.owners).retain(|_, id| !dead.contains(id));
        }
    }

    /// Accepts clients until [`Controller::shutdown`]; one thread per session.
    pub fn serve(self: &Arc<Self>, listener: TcpListener) -> std::io::Result<()> {
        listener.set_nonblocking(true)?;
        while !self.stop.load(Ordering::Relaxed) {
            match listener.accept() {
                Ok((stream, _)) => {
                    stream.set_nonblocking(false)?;
                    let me = self.clone();
                    std::thread::spawn(move || me.session(stream));
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    std::thread::sleep(std::time::Duration::from_millis(10));
                }
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    fn reply(stream: &mut TcpStream, r: &Reply) -> std::io::Result<()> {
        stream.write_all(&r.to_bytes())
    }

    fn with_session(&self, id: u64, f: impl FnOnce(&mut Session)) {
        if let Some(s) = lock(&self.sessions).iter_mut().find(|s| s.id == id) {
            f(s);
        }
    }

    fn session(self: Arc<Self>, mut stream: TcpStream) {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let _ = stream.set_nodelay(true);
        let _ = stream.set_read_timeout(Some(std::time::Duration::from_millis(100)));
        let Ok(out) = stream.try_clone() else { return };
        lock(&self.sessions).push(Session {
            id,
            stream: out,
            recipe: None,
            every: 1,
            started: false,
            counter: 0,
            buf: Vec::with_capacity(512),
        });
        let mut framer = Framer::new();
        let mut chunk = [0u8; 4096];
        let mut inputs: Vec<Recipe> = Vec::new();
        let mut v2 = false;
        'conn: while !self.stop.load(Ordering::Relaxed) {
            match stream.read(&mut chunk) {
                Ok(0) => break,
                Ok(n) => framer.push(&chunk[..n]),
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => continue,
                Err(_) => break,
            }
            loop {
                let (k, p) = match framer.next_package() {
                    Ok(Some(x)) => x,
                    Ok(None) => break,
                    Err(_) => break 'conn, // not RTDE: drop the client
                };
                let Ok(req) = codec::decode_request_parts(k, p) else { break 'conn };
                let r = match req {
                    Request::ProtocolVersion(v) => {
                        v2 = v == 2;
                        Self::reply(&mut stream, &Reply::ProtocolVersion(v2))
                    }
                    Request::UrcontrolVersion => Self::reply(&mut stream, &Reply::UrcontrolVersion(self.version)),
                    Request::SetupOutputs { frequency, names } => {
                        let types: Vec<Option<Type>> = names.iter().map(|n| output_type(n)).collect();
                        let ok = v2 && !names.is_empty() && types.iter().all(Option::is_some);
                        let ok = ok && frequency > 0.0 && frequency <= self.max_hz;
                        let text: Vec<String> =
                            types.iter().map(|t| t.map_or("NOT_FOUND".to_owned(), |t| t.name().to_owned())).collect();
                        if ok {
                            let recipe = Recipe::new(1, names, types.into_iter().flatten().collect());
                            let every = (self.max_hz / frequency).floor().max(1.0) as u64;
                            self.with_session(id, |s| {
                                s.recipe = Some(recipe);
                                s.every = every;
                            });
                        }
                        let recipe = if ok { 1 } else { 0 };
                        Self::reply(&mut stream, &Reply::SetupOutputs { recipe, types: text })
                    }
                    Request::SetupInputs(names) => {
                        let mut owners = lock(&self.owners);
                        let text: Vec<String> = names
                            .iter()
                            .map(|n| match input_type(n) {
                                None => "NOT_FOUND".to_owned(),
                                Some(_) if owners.get(n).is_some_and(|o| *o != id) => "IN_USE".to_owned(),
                                Some(t) => t.name().to_owned(),
                            })
                            .collect();
                        let ok = v2 && !names.is_empty() && text.iter().all(|t| Type::parse(t).is_some());
                        let recipe = if ok && inputs.len() < 255 {
                            for n in &names {
                                owners.insert(n.clone(), id);
                            }
                            let types = text.iter().filter_map(|t| Type::parse(t)).collect();
                            inputs.push(Recipe::new(inputs.len() as u8 + 1, names, types));
                            inputs.len() as u8
                        } else {
                            0
                        };
                        drop(owners);
                        Self::reply(&mut stream, &Reply::SetupInputs { recipe, types: text })
                    }
                    Request::Start => {
                        let mut ok = false;
                        self.with_session(id, |s| {
                            ok = s.recipe.is_some() || !inputs.is_empty();
                            s.started = ok;
                            s.counter = 0;
                        });
                        Self::reply(&mut stream, &Reply::Start(ok))
                    }
                    Request::Pause => {
                        self.with_session(id, |s| s.started = false);
                        Self::reply(&mut stream, &Reply::Pause(true))
                    }
                    Request::Data { recipe, payload } => {
                        let Some(r) = inputs.get(usize::from(recipe).wrapping_sub(1)) else { break 'conn };
                        let Ok(values) = r.unpack(&payload) else { break 'conn };
                        let mut fields = lock(&self.fields);
                        for (n, v) in r.names.iter().zip(values) {
                            fields.set(n, v);
                        }
                        self.last_input_ns.store(self.epoch.elapsed().as_nanos().max(1) as u64, Ordering::Relaxed);
                        Ok(())
                    }
                    Request::Text { .. } => Ok(()),
                };
                if r.is_err() {
                    break 'conn;
                }
            }
        }
        lock(&self.sessions).retain(|s| s.id != id);
        lock(&self.owners).retain(|_, o| *o != id);
        let _ = stream.shutdown(std::net::Shutdown::Both);
    }
}

/// Accepts URScript programs on a script port (30001–30003): each connection's text, once the
/// client stops sending (closes, or 200 ms of silence), goes to `on_program`.
pub fn serve_scripts(
    listener: TcpListener,
    stop: Arc<AtomicBool>,
    on_program: Arc<dyn Fn(String) + Send + Sync>,
) -> std::io::Result<()> {
    serve_primary(listener, stop, on_program, None)
}

/// A script port that is also the primary interface: besides taking programs, it sends every
/// client `state()` (robot-state packets, [`crate::primary`]) on connection and then at 10 Hz,
/// until the client goes or sends a program.
pub fn serve_primary(
    listener: TcpListener,
    stop: Arc<AtomicBool>,
    on_program: Arc<dyn Fn(String) + Send + Sync>,
    state: Option<Arc<dyn Fn() -> Vec<u8> + Send + Sync>>,
) -> std::io::Result<()> {
    use std::io::Write as _;
    listener.set_nonblocking(true)?;
    while !stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((mut stream, _)) => {
                stream.set_nonblocking(false)?;
                let f = on_program.clone();
                let stop = stop.clone();
                let state = state.clone();
                std::thread::spawn(move || {
                    let period = std::time::Duration::from_millis(if state.is_some() { 100 } else { 200 });
                    let _ = stream.set_read_timeout(Some(period));
                    let _ = stream.set_write_timeout(Some(std::time::Duration::from_millis(500)));
                    let send = |s: &mut TcpStream| match &state {
                        Some(st) => s.write_all(&st()).is_ok(),
                        None => true,
                    };
                    if !send(&mut stream) {
                        return;
                    }
                    let mut text = Vec::new();
                    let mut chunk = [0u8; 4096];
                    loop {
                        match stream.read(&mut chunk) {
                            Ok(0) => break,
                            Ok(n) => text.extend_from_slice(&chunk[..n]),
                            Err(_) if !text.is_empty() => break,
                            Err(_) if stop.load(Ordering::Relaxed) => return,
                            Err(_) => {
                                if !send(&mut stream) {
                                    return;
                                }
                                continue;
                            }
                        }
                        if text.len() > 1 << 20 {
                            return; // not a program
                        }
                    }
                    if !text.is_empty() {
                        f(String::from_utf8_lossy(&text).into_owned());
                    }
                });
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// Sends a URScript program to a script port (a newline is appended: the controller needs it).
pub fn send_script(addr: &str, program: &str, timeout: std::time::Duration) -> std::io::Result<()> {
    use std::net::ToSocketAddrs;
    let a = addr
        .to_socket_addrs()?
        .next()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::NotFound, format!("{addr}: no address")))?;
    let mut s = TcpStream::connect_timeout(&a, timeout)?;
    s.set_write_timeout(Some(timeout))?;
    s.write_all(program.as_bytes())?;
    if !program.ends_with('\n') {
        s.write_all(b"\n")?;
    }
    s.flush()?;
    s.shutdown(std::net::Shutdown::Write)
}
