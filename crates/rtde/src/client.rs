//! The RTDE client: handshake, recipes, data packages. Blocking, with a timeout on every read.

use crate::codec::{self, DecodeError, Framer, Recipe, Reply, Request, kind};
use crate::types::{Type, Value};
use std::io::{Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

/// Why the client failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ClientError {
    /// Connecting, reading or writing failed.
    #[error("RTDE {what}: {source}")]
    Io {
        /// The step.
        what: String,
        /// The error.
        source: std::io::Error,
    },
    /// No reply within the timeout.
    #[error("RTDE: no {0} within the timeout")]
    Timeout(String),
    /// The controller closed the connection.
    #[error("RTDE: the controller closed the connection")]
    Closed,
    /// The controller refused the protocol version.
    #[error("RTDE: the controller refused protocol version {0}")]
    VersionRefused(u16),
    /// Variables the controller does not know.
    #[error("RTDE: the controller does not know {0:?} (NOT_FOUND)")]
    NotFound(Vec<String>),
    /// Input variables another client already controls.
    #[error("RTDE: input variables {0:?} are controlled by another client (IN_USE)")]
    InUse(Vec<String>),
    /// The controller refused start or pause.
    #[error("RTDE: the controller refused to {0}")]
    Refused(&'static str),
    /// Bytes that are not RTDE.
    #[error("RTDE: {0}")]
    Decode(#[from] DecodeError),
    /// A valid package that is not the expected reply.
    #[error("RTDE: expected a `{expected}` reply, got `{got}`")]
    Unexpected {
        /// Expected type letter.
        expected: char,
        /// Received type letter.
        got: char,
    },
    /// A reply inconsistent with its request.
    #[error("RTDE: {0}")]
    Protocol(String),
}

fn io(what: &str) -> impl FnOnce(std::io::Error) -> ClientError + '_ {
    move |source| ClientError::Io { what: what.to_owned(), source }
}

pub use crate::messages::{Messages, TextMessage};

/// Reads packages from a stream, with text messages set aside.
#[derive(Debug)]
pub struct Reader {
    stream: TcpStream,
    framer: Framer,
    chunk: Box<[u8; 4096]>,
    /// Text messages received (interleaved anywhere; never a reply): the newest, kept without
    /// allocating.
    pub messages: Box<Messages>,
}

impl Reader {
    fn new(stream: TcpStream) -> Self {
        Self { stream, framer: Framer::new(), chunk: Box::new([0; 4096]), messages: Box::default() }
    }

    /// The next package that is not a text message, within `timeout`, passed to `f` as
    /// (type letter, payload).
    pub fn next<R>(
        &mut self,
        timeout: Duration,
        what: &str,
        mut f: impl FnMut(u8, &[u8]) -> Result<R, ClientError>,
    ) -> Result<R, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            while let Some((k, p)) = self.framer.next_package()? {
                if k == kind::TEXT_MESSAGE {
                    let (message, source, level) = codec::text_parts(p)?;
                    self.messages.push(level, source, message);
                    continue;
                }
                return f(k, p);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(ClientError::Timeout(what.to_owned()));
            }
            self.stream.set_read_timeout(Some(left)).map_err(io("socket"))?;
            match self.stream.read(&mut self.chunk[..]) {
                Ok(0) => return Err(ClientError::Closed),
                Ok(n) => self.framer.push(&self.chunk[..n]),
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                    return Err(ClientError::Timeout(what.to_owned()));
                }
                Err(e) => return Err(ClientError::Io { what: "read".into(), source: e }),
            }
        }
    }

    /// One read from the socket, waiting up to `timeout` for bytes (what arrives goes to the
    /// framer; take it with [`Reader::next_buffered`]). `Ok(false)` when nothing came in time.
    pub fn read_some(&mut self, timeout: Duration) -> Result<bool, ClientError> {
        self.stream.set_read_timeout(Some(timeout.max(Duration::from_micros(1)))).map_err(io("socket"))?;
        match self.stream.read(&mut self.chunk[..]) {
            Ok(0) => Err(ClientError::Closed),
            Ok(n) => {
                self.framer.push(&self.chunk[..n]);
                Ok(true)
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted
                ) =>
            {
                Ok(false)
            }
            Err(e) => Err(ClientError::Io { what: "read".into(), source: e }),
        }
    }

    /// The next data package of `recipe` already buffered, decoded into `out`; `Ok(false)` when
    /// none is buffered. Text messages on the way are set aside.
    pub fn next_buffered(&mut self, recipe: &Recipe, out: &mut Vec<Value>) -> Result<bool, ClientError> {
        while let Some((k, p)) = self.framer.next_package()? {
            match k {
                kind::TEXT_MESSAGE => {
                    let (message, source, level) = codec::text_parts(p)?;
                    self.messages.push(level, source, message);
                }
                kind::DATA => {
                    let (_, fields) = p.split_first().ok_or(ClientError::Decode(DecodeError::BadPayload {
                        kind: 'U',
                        what: "no recipe id".into(),
                    }))?;
                    recipe.unpack_into(fields, out)?;
                    return Ok(true);
                }
                other => return Err(ClientError::Unexpected { expected: 'U', got: other as char }),
            }
        }
        Ok(false)
    }

    /// The next data package of `recipe`, decoded into `out` (reused: no allocation per package).
    pub fn recv_data(&mut self, recipe: &Recipe, timeout: Duration, out: &mut Vec<Value>) -> Result<(), ClientError> {
        self.next(timeout, "data package", |k, p| {
            if k != kind::DATA {
                return Err(ClientError::Unexpected { expected: 'U', got: k as char });
            }
            let (_, fields) = p
                .split_first()
                .ok_or(ClientError::Decode(DecodeError::BadPayload { kind: 'U', what: "no recipe id".into() }))?;
            recipe.unpack_into(fields, out).map_err(ClientError::from)
        })
    }
}

/// Writes input data packages.
#[derive(Debug)]
pub struct Writer {
    stream: TcpStream,
    pkg: Vec<u8>,
}

impl Writer {
    /// Sends one input package of `recipe` with `values` (all of its fields). Reuses its buffer:
    /// no allocation once it has grown to the recipe's size.
    pub fn send_inputs(&mut self, recipe: &Recipe, values: &[Value]) -> Result<(), ClientError> {
        self.pkg.clear();
        let mut packed = Ok(());
        codec::encode_data_with(recipe.id, &mut self.pkg, |out| packed = recipe.pack(values, out));
        packed.map_err(ClientError::Protocol)?;
        self.stream.write_all(&self.pkg).map_err(io("write"))
    }

    /// Sends raw bytes (a whole package).
    pub fn send_raw(&mut self, bytes: &[u8]) -> Result<(), ClientError> {
        self.stream.write_all(bytes).map_err(io("write"))
    }

    /// Shuts the connection down (both directions).
    pub fn shutdown(&self) {
        let _ = self.stream.shutdown(std::net::Shutdown::Both);
    }
}

/// An RTDE connection: handshake done, recipes set up by the caller.
#[derive(Debug)]
pub struct Client {
    reader: Reader,
    writer: Writer,
    version: [u32; 4],
    timeout: Duration,
    output: Option<Recipe>,
}

impl Client {
    /// Connects, negotiates protocol version 2 and reads the controller version.
    pub fn connect(addr: impl ToSocketAddrs, timeout: Duration) -> Result<Self, ClientError> {
        let addr = addr
            .to_socket_addrs()
            .map_err(io("address"))?
            .next()
            .ok_or_else(|| ClientError::Protocol("no address".into()))?;
        let stream = TcpStream::connect_timeout(&addr, timeout).map_err(io("connect"))?;
        stream.set_nodelay(true).map_err(io("socket"))?;
        stream.set_write_timeout(Some(timeout)).map_err(io("socket"))?;
        let writer = Writer { stream: stream.try_clone().map_err(io("socket"))?, pkg: Vec::with_capacity(512) };
        let mut c = Client { reader: Reader::new(stream), writer, version: [0; 4], timeout, output: None };
        match c.request(&Request::ProtocolVersion(2), kind::PROTOCOL_VERSION)? {
            Reply::ProtocolVersion(true) => {}
            _ => return Err(ClientError::VersionRefused(2)),
        }
        match c.request(&Request::UrcontrolVersion, kind::URCONTROL_VERSION)? {
            Reply::UrcontrolVersion(v) => c.version = v,
            _ => return Err(ClientError::Protocol("no controller version".into())),
        }
        Ok(c)
    }

    fn request(&mut self, req: &Request, expect: u8) -> Result<Reply, ClientError> {
        self.writer.send_raw(&req.to_bytes())?;
        let what = format!("`{}` reply", expect as char);
        self.reader.next(self.timeout, &what, |k, p| {
            if k != expect {
                return Err(ClientError::Unexpected { expected: expect as char, got: k as char });
            }
            Ok(codec::decode_reply_parts(k, p)?)
        })
    }

    /// The controller version: major, minor, bugfix, build.
    pub fn controller_version(&self) -> [u32; 4] {
        self.version
    }

    /// The controller's highest output rate: 125 Hz on CB3 (major ≤ 3), 500 Hz on e-Series.
    pub fn max_frequency(&self) -> f64 {
        if self.version[0] <= 3 { 125.0 } else { 500.0 }
    }

    /// Sets up the output recipe.
    pub fn setup_outputs(&mut self, frequency: f64, names: &[&str]) -> Result<Recipe, ClientError> {
        let req = Request::SetupOutputs { frequency, names: names.iter().map(|s| s.to_string()).collect() };
        let Reply::SetupOutputs { recipe, types } = self.request(&req, kind::SETUP_OUTPUTS)? else {
            return Err(ClientError::Protocol("setup outputs".into()));
        };
        let r = recipe_from(recipe, names, &types)?;
        if recipe == 0 {
            return Err(ClientError::Protocol(format!(
                "the controller refused the output recipe ({frequency} Hz; this controller streams at most {} Hz)",
                self.max_frequency()
            )));
        }
        self.output = Some(r.clone());
        Ok(r)
    }

    /// Sets up one input recipe.
    pub fn setup_inputs(&mut self, names: &[&str]) -> Result<Recipe, ClientError> {
        let req = Request::SetupInputs(names.iter().map(|s| s.to_string()).collect());
        let Reply::SetupInputs { recipe, types } = self.request(&req, kind::SETUP_INPUTS)? else {
            return Err(ClientError::Protocol("setup inputs".into()));
        };
        let r = recipe_from(recipe, names, &types)?;
        if recipe == 0 {
            return Err(ClientError::Protocol("the controller refused the input recipe".into()));
        }
        Ok(r)
    }

    /// Starts the output stream.
    pub fn start(&mut self) -> Result<(), ClientError> {
        match self.request(&Request::Start, kind::START)? {
            Reply::Start(true) => Ok(()),
            _ => Err(ClientError::Refused("start")),
        }
    }

    /// Pauses the output stream (data packages still buffered are skipped).
    pub fn pause(&mut self) -> Result<(), ClientError> {
        self.writer.send_raw(&Request::Pause.to_bytes())?;
        loop {
            let r = self.reader.next(self.timeout, "`P` reply", |k, p| {
                Ok((k == kind::PAUSE).then(|| codec::decode_reply_parts(k, p)).transpose()?)
            })?;
            match r {
                Some(Reply::Pause(true)) => return Ok(()),
                Some(_) => return Err(ClientError::Refused("pause")),
                None => continue, // a data package still in flight
            }
        }
    }

    /// The next data package of the output recipe.
    pub fn recv_data(&mut self, out: &mut Vec<Value>) -> Result<(), ClientError> {
        let recipe = self.output.as_ref().ok_or_else(|| ClientError::Protocol("no output recipe".into()))?;
        self.reader.recv_data(recipe, self.timeout, out)
    }

    /// Sends an input package.
    pub fn send_inputs(&mut self, recipe: &Recipe, values: &[Value]) -> Result<(), ClientError> {
        self.writer.send_inputs(recipe, values)
    }

    /// Text messages received: the newest [`crate::messages::RING`], and the counts.
    pub fn messages(&self) -> &Messages {
        &self.reader.messages
    }

    /// Splits into a reader (for a receiving thread) and a writer.
    pub fn into_split(self) -> (Reader, Writer) {
        (self.reader, self.writer)
    }
}

fn recipe_from(id: u8, names: &[&str], types: &[String]) -> Result<Recipe, ClientError> {
    if types.len() != names.len() {
        return Err(ClientError::Protocol(format!("{} types for {} names", types.len(), names.len())));
    }
    let pick = |tag: &str| -> Vec<String> {
        names.iter().zip(types).filter(|(_, t)| *t == tag).map(|(n, _)| n.to_string()).collect()
    };
    let (nf, iu) = (pick("NOT_FOUND"), pick("IN_USE"));
    if !nf.is_empty() {
        return Err(ClientError::NotFound(nf));
    }
    if !iu.is_empty() {
        return Err(ClientError::InUse(iu));
    }
    let parsed = types
        .iter()
        .map(|t| Type::parse(t).ok_or_else(|| ClientError::Protocol(format!("unknown type `{t}`"))))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Recipe::new(id, names.iter().map(|s| s.to_string()).collect(), parsed))
}
