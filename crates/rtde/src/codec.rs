//! RTDE packages on the wire: a 3-byte header (`u16` total size including the header, `u8` type
//! letter) and a payload; every field big-endian. Requests and replies share type letters, so
//! there is one decoder per direction: [`decode_request`] (what a controller receives) and
//! [`decode_reply`] (what a client receives). [`Framer`] cuts a TCP byte stream into packages.

pub use crate::recipe::Recipe;

/// Header size (bytes).
pub const HEADER: usize = 3;
/// Largest package (the size field is a `u16`).
pub const MAX_PACKAGE: usize = u16::MAX as usize;

/// Package type letters.
pub mod kind {
    /// RTDE_REQUEST_PROTOCOL_VERSION.
    pub const PROTOCOL_VERSION: u8 = b'V';
    /// RTDE_GET_URCONTROL_VERSION.
    pub const URCONTROL_VERSION: u8 = b'v';
    /// RTDE_TEXT_MESSAGE.
    pub const TEXT_MESSAGE: u8 = b'M';
    /// RTDE_DATA_PACKAGE.
    pub const DATA: u8 = b'U';
    /// RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS.
    pub const SETUP_OUTPUTS: u8 = b'O';
    /// RTDE_CONTROL_PACKAGE_SETUP_INPUTS.
    pub const SETUP_INPUTS: u8 = b'I';
    /// RTDE_CONTROL_PACKAGE_START.
    pub const START: u8 = b'S';
    /// RTDE_CONTROL_PACKAGE_PAUSE.
    pub const PAUSE: u8 = b'P';
}

/// Why bytes are not a valid package.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Fewer bytes than the header or the size field promise.
    #[error("truncated package: {needed} bytes needed, {got} present")]
    Truncated {
        /// Bytes the package needs.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// The size field is smaller than the header.
    #[error("package size {0} is smaller than the 3-byte header")]
    BadSize(usize),
    /// An unknown type letter.
    #[error("unknown package type {0:#04x}")]
    UnknownType(u8),
    /// The payload does not have the layout of its type.
    #[error("package `{kind}`: {what}")]
    BadPayload {
        /// Type letter.
        kind: char,
        /// What is wrong.
        what: String,
    },
}

pub(crate) fn bad(kind: u8, what: impl Into<String>) -> DecodeError {
    DecodeError::BadPayload { kind: kind as char, what: what.into() }
}

/// Warning level of a text message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// 0.
    Exception,
    /// 1.
    Error,
    /// 2.
    Warning,
    /// 3.
    Info,
    /// Any other value.
    Other(u8),
}

impl Level {
    fn from_u8(v: u8) -> Self {
        match v {
            0 => Level::Exception,
            1 => Level::Error,
            2 => Level::Warning,
            3 => Level::Info,
            x => Level::Other(x),
        }
    }

    fn to_u8(self) -> u8 {
        match self {
            Level::Exception => 0,
            Level::Error => 1,
            Level::Warning => 2,
            Level::Info => 3,
            Level::Other(x) => x,
        }
    }
}

/// A package a client sends to the controller.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// `V`: the protocol version the client wants (2).
    ProtocolVersion(u16),
    /// `v`.
    UrcontrolVersion,
    /// `O` (v2): output frequency (Hz) and variable names.
    SetupOutputs {
        /// Hz.
        frequency: f64,
        /// Variable names.
        names: Vec<String>,
    },
    /// `I`: variable names of one input recipe.
    SetupInputs(Vec<String>),
    /// `S`.
    Start,
    /// `P`.
    Pause,
    /// `U`: an input recipe's values, serialized in recipe order.
    Data {
        /// Input recipe id.
        recipe: u8,
        /// The fields, raw.
        payload: Vec<u8>,
    },
    /// `M` (v2).
    Text {
        /// Message.
        message: String,
        /// Source.
        source: String,
        /// Level.
        level: Level,
    },
}

/// A package the controller sends to a client.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// `V`: accepted or not.
    ProtocolVersion(bool),
    /// `v`: major, minor, bugfix, build.
    UrcontrolVersion([u32; 4]),
    /// `O`: output recipe id and one type per requested name (`NOT_FOUND` for unknown names).
    SetupOutputs {
        /// Recipe id.
        recipe: u8,
        /// Type names as sent.
        types: Vec<String>,
    },
    /// `I`: input recipe id (0 when refused) and the types (`NOT_FOUND`, `IN_USE`).
    SetupInputs {
        /// Recipe id.
        recipe: u8,
        /// Type names as sent.
        types: Vec<String>,
    },
    /// `S`: accepted.
    Start(bool),
    /// `P`: accepted.
    Pause(bool),
    /// `U`: the output recipe's values.
    Data {
        /// Output recipe id.
        recipe: u8,
        /// The fields, raw.
        payload: Vec<u8>,
    },
    /// `M` (v2).
    Text {
        /// Message.
        message: String,
        /// Source.
        source: String,
        /// Level.
        level: Level,
    },
}

fn frame(kind: u8, payload: &[u8], out: &mut Vec<u8>) {
    let size = (HEADER + payload.len()).min(MAX_PACKAGE) as u16;
    out.extend_from_slice(&size.to_be_bytes());
    out.push(kind);
    out.extend_from_slice(&payload[..(size as usize - HEADER)]);
}

fn names(list: &[String]) -> Vec<u8> {
    list.join(",").into_bytes()
}

fn text_payload(message: &str, source: &str, level: Level) -> Vec<u8> {
    let (m, s) = (&message.as_bytes()[..message.len().min(255)], &source.as_bytes()[..source.len().min(255)]);
    let mut p = Vec::with_capacity(3 + m.len() + s.len());
    p.push(m.len() as u8);
    p.extend_from_slice(m);
    p.push(s.len() as u8);
    p.extend_from_slice(s);
    p.push(level.to_u8());
    p
}

impl Request {
    /// Appends the package's bytes to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Request::ProtocolVersion(v) => frame(kind::PROTOCOL_VERSION, &v.to_be_bytes(), out),
            Request::UrcontrolVersion => frame(kind::URCONTROL_VERSION, &[], out),
            Request::SetupOutputs { frequency, names: n } => {
                let mut p = frequency.to_be_bytes().to_vec();
                p.extend_from_slice(&names(n));
                frame(kind::SETUP_OUTPUTS, &p, out);
            }
            Request::SetupInputs(n) => frame(kind::SETUP_INPUTS, &names(n), out),
            Request::Start => frame(kind::START, &[], out),
            Request::Pause => frame(kind::PAUSE, &[], out),
            Request::Data { recipe, payload } => encode_data(*recipe, payload, out),
            Request::Text { message, source, level } => {
                frame(kind::TEXT_MESSAGE, &text_payload(message, source, *level), out)
            }
        }
    }

    /// The package as bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::new();
        self.encode(&mut v);
        v
    }
}

impl Reply {
    /// Appends the package's bytes to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Reply::ProtocolVersion(ok) => frame(kind::PROTOCOL_VERSION, &[u8::from(*ok)], out),
            Reply::UrcontrolVersion(v) => {
                let p: Vec<u8> = v.iter().flat_map(|x| x.to_be_bytes()).collect();
                frame(kind::URCONTROL_VERSION, &p, out);
            }
            Reply::SetupOutputs { recipe, types } | Reply::SetupInputs { recipe, types } => {
                let mut p = vec![*recipe];
                p.extend_from_slice(&names(types));
                let k =
                    if matches!(self, Reply::SetupOutputs { .. }) { kind::SETUP_OUTPUTS } else { kind::SETUP_INPUTS };
                frame(k, &p, out);
            }
            Reply::Start(ok) => frame(kind::START, &[u8::from(*ok)], out),
            Reply::Pause(ok) => frame(kind::PAUSE, &[u8::from(*ok)], out),
            Reply::Data { recipe, payload } => encode_data(*recipe, payload, out),
            Reply::Text { message, source, level } => {
                frame(kind::TEXT_MESSAGE, &text_payload(message, source, *level), out)
            }
        }
    }

    /// The package as bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::new();
        self.encode(&mut v);
        v
    }
}

/// Appends a data package (`U`, recipe id, fields) without building a [`Request`]/[`Reply`].
pub fn encode_data(recipe: u8, payload: &[u8], out: &mut Vec<u8>) {
    encode_data_with(recipe, out, |o| o.extend_from_slice(payload));
}

/// Appends a data package whose fields `fields` writes in place (no intermediate buffer).
pub fn encode_data_with(recipe: u8, out: &mut Vec<u8>, fields: impl FnOnce(&mut Vec<u8>)) {
    let at = out.len();
    out.extend_from_slice(&[0, 0, kind::DATA, recipe]);
    fields(out);
    let size = ((out.len() - at).min(MAX_PACKAGE)) as u16;
    out[at..at + 2].copy_from_slice(&size.to_be_bytes());
}

/// One package cut off a buffer: type letter, payload, bytes consumed.
pub type Split<'a> = (u8, &'a [u8], usize);

/// Splits one package off the front of `buf`: `Ok(None)` when more bytes are needed, else the
/// type letter, the payload, and the bytes consumed.
pub fn split(buf: &[u8]) -> Result<Option<Split<'_>>, DecodeError> {
    if buf.len() < HEADER {
        return Ok(None);
    }
    let size = u16::from_be_bytes([buf[0], buf[1]]) as usize;
    if size < HEADER {
        return Err(DecodeError::BadSize(size));
    }
    if buf.len() < size {
        return Ok(None);
    }
    Ok(Some((buf[2], &buf[HEADER..size], size)))
}

/// One complete package (exactly): header and payload.
fn whole(bytes: &[u8]) -> Result<(u8, &[u8]), DecodeError> {
    match split(bytes)? {
        Some((k, p, n)) if n == bytes.len() => Ok((k, p)),
        Some((_, _, n)) => Err(DecodeError::BadPayload {
            kind: bytes[2] as char,
            what: format!("{} bytes after the package's {n}", bytes.len() - n),
        }),
        None => Err(DecodeError::Truncated {
            needed: if bytes.len() < HEADER { HEADER } else { u16::from_be_bytes([bytes[0], bytes[1]]) as usize },
            got: bytes.len(),
        }),
    }
}

fn string(k: u8, p: &[u8]) -> Result<String, DecodeError> {
    std::str::from_utf8(p).map(str::to_owned).map_err(|_| bad(k, "not ASCII/UTF-8 text"))
}

/// Splits a comma-separated list, dropping empty tokens (ur_rtde sends a trailing comma).
fn list(k: u8, p: &[u8]) -> Result<Vec<String>, DecodeError> {
    Ok(string(k, p)?.split(',').map(str::trim).filter(|s| !s.is_empty()).map(str::to_owned).collect())
}

fn text(p: &[u8]) -> Result<(String, String, Level), DecodeError> {
    let (m, s, level) = text_parts(p)?;
    Ok((String::from_utf8_lossy(m).into_owned(), String::from_utf8_lossy(s).into_owned(), level))
}

/// A text message's payload as (message, source, level), borrowed: no allocation.
pub fn text_parts(p: &[u8]) -> Result<(&[u8], &[u8], Level), DecodeError> {
    let k = kind::TEXT_MESSAGE;
    let n = *p.first().ok_or_else(|| bad(k, "empty text message"))? as usize;
    let m = p.get(1..1 + n).ok_or_else(|| bad(k, "message longer than the package"))?;
    let s_len = *p.get(1 + n).ok_or_else(|| bad(k, "no source length"))? as usize;
    let s = p.get(2 + n..2 + n + s_len).ok_or_else(|| bad(k, "source longer than the package"))?;
    let level = *p.get(2 + n + s_len).ok_or_else(|| bad(k, "no warning level"))?;
    if p.len() != 3 + n + s_len {
        return Err(bad(k, "bytes after the warning level"));
    }
    Ok((m, s, Level::from_u8(level)))
}

fn exact<const N: usize>(k: u8, p: &[u8]) -> Result<[u8; N], DecodeError> {
    p.try_into().map_err(|_| bad(k, format!("payload of {} bytes, expected {N}", p.len())))
}

/// Decodes one whole package a controller receives.
pub fn decode_request(bytes: &[u8]) -> Result<Request, DecodeError> {
    let (k, p) = whole(bytes)?;
    decode_request_parts(k, p)
}

/// As [`decode_request`], from the type letter and payload ([`split`]).
pub fn decode_request_parts(k: u8, p: &[u8]) -> Result<Request, DecodeError> {
    Ok(match k {
        kind::PROTOCOL_VERSION => Request::ProtocolVersion(u16::from_be_bytes(exact::<2>(k, p)?)),
        kind::URCONTROL_VERSION => {
            exact::<0>(k, p)?;
            Request::UrcontrolVersion
        }
        kind::SETUP_OUTPUTS => {
            let f = p.get(..8).ok_or_else(|| bad(k, "no output frequency"))?;
            let frequency = f64::from_be_bytes(f.try_into().map_err(|_| bad(k, "frequency"))?);
            Request::SetupOutputs { frequency, names: list(k, &p[8..])? }
        }
        kind::SETUP_INPUTS => Request::SetupInputs(list(k, p)?),
        kind::START => {
            exact::<0>(k, p)?;
            Request::Start
        }
        kind::PAUSE => {
            exact::<0>(k, p)?;
            Request::Pause
        }
        kind::DATA => {
            let (&recipe, rest) = p.split_first().ok_or_else(|| bad(k, "no recipe id"))?;
            Request::Data { recipe, payload: rest.to_vec() }
        }
        kind::TEXT_MESSAGE => {
            let (message, source, level) = text(p)?;
            Request::Text { message, source, level }
        }
        other => return Err(DecodeError::UnknownType(other)),
    })
}

/// Decodes one whole package a client receives.
pub fn decode_reply(bytes: &[u8]) -> Result<Reply, DecodeError> {
    let (k, p) = whole(bytes)?;
    decode_reply_parts(k, p)
}

fn flag(k: u8, p: &[u8]) -> Result<bool, DecodeError> {
    Ok(exact::<1>(k, p)?[0] != 0)
}

/// As [`decode_reply`], from the type letter and payload ([`split`]).
pub fn decode_reply_parts(k: u8, p: &[u8]) -> Result<Reply, DecodeError> {
    Ok(match k {
        kind::PROTOCOL_VERSION => Reply::ProtocolVersion(flag(k, p)?),
        kind::URCONTROL_VERSION => {
            let b = exact::<16>(k, p)?;
            Reply::UrcontrolVersion(std::array::from_fn(|i| {
                u32::from_be_bytes([b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]])
            }))
        }
        kind::SETUP_OUTPUTS | kind::SETUP_INPUTS => {
            let (&recipe, rest) = p.split_first().ok_or_else(|| bad(k, "no recipe id"))?;
            let types = list(k, rest)?;
            if k == kind::SETUP_OUTPUTS {
                Reply::SetupOutputs { recipe, types }
            } else {
                Reply::SetupInputs { recipe, types }
            }
        }
        kind::START => Reply::Start(flag(k, p)?),
        kind::PAUSE => Reply::Pause(flag(k, p)?),
        kind::DATA => {
            let (&recipe, rest) = p.split_first().ok_or_else(|| bad(k, "no recipe id"))?;
            Reply::Data { recipe, payload: rest.to_vec() }
        }
        kind::TEXT_MESSAGE => {
            let (message, source, level) = text(p)?;
            Reply::Text { message, source, level }
        }
        other => return Err(DecodeError::UnknownType(other)),
    })
}

/// Accumulates bytes read from a TCP stream and yields whole packages.
#[derive(Debug, Default)]
pub struct Framer {
    buf: Vec<u8>,
    start: usize,
}

impl Framer {
    /// Bytes one read may push (the readers' chunk).
    pub const CHUNK: usize = 4096;

    /// An empty framer, with room for one read beside the largest package left partly read: a
    /// reader that takes every whole package before it reads again never makes it grow (no
    /// allocation once running).
    pub fn new() -> Self {
        Self { buf: Vec::with_capacity(Self::CHUNK + MAX_PACKAGE), start: 0 }
    }

    /// Appends bytes read from the stream. The bytes already taken are dropped first when the
    /// new ones would not fit (a move within the buffer, never a reallocation for a reader that
    /// takes every whole package and reads at most [`Framer::CHUNK`] bytes at a time).
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 && (self.start == self.buf.len() || self.buf.len() + bytes.len() > self.buf.capacity()) {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// The buffer's capacity (bytes): constant for a reader as above.
    pub fn capacity(&self) -> usize {
        self.buf.capacity()
    }

    /// The next whole package (type letter, payload), if one is buffered.
    pub fn next_package(&mut self) -> Result<Option<(u8, &[u8])>, DecodeError> {
        if self.start > 4096 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        match split(&self.buf[self.start..])? {
            Some((_, _, n)) => {
                let at = self.start;
                self.start += n;
                Ok(Some((self.buf[at + 2], &self.buf[at + HEADER..at + n])))
            }
            None => Ok(None),
        }
    }
}
