//! The two message enums: what a client sends ([`ClientMessage`]) and what the controller
//! sends ([`ServerMessage`]), with text messages and their levels.
use super::*;

/// Severity of a text message (the protocol's warning levels).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Level {
    Exception = 0,
    Error = 1,
    Warning = 2,
    Info = 3,
}

impl Level {
    pub(super) fn from_u8(v: u8) -> Result<Level, DecodeError> {
        Ok(match v {
            0 => Level::Exception,
            1 => Level::Error,
            2 => Level::Warning,
            3 => Level::Info,
            other => return Err(DecodeError::BadLevel(other)),
        })
    }
}

/// A text message (`M`): message, source and level, each string at most 255 bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TextMessage {
    pub message: String,
    pub source: String,
    pub level: Level,
}

impl TextMessage {
    /// A message; strings longer than 255 bytes are cut at a character boundary.
    pub fn new(level: Level, source: &str, message: &str) -> Self {
        Self { message: truncate(message, 255).into(), source: truncate(source, 255).into(), level }
    }
}

pub(super) fn truncate(s: &str, max: usize) -> &str {
    if s.len() <= max {
        return s;
    }
    let mut end = max;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

/// What a client sends to the controller.
#[derive(Clone, Debug, PartialEq)]
pub enum ClientMessage {
    /// `V`: the protocol version the client wants.
    RequestProtocolVersion(u16),
    /// `v`: asks for the controller version.
    GetControllerVersion,
    /// `O`: the variables to stream, and at which rate (Hz).
    SetupOutputs { frequency: f64, variables: Vec<String> },
    /// `I`: the variables the client will write.
    SetupInputs { variables: Vec<String> },
    /// `S`: start streaming.
    Start,
    /// `P`: pause streaming.
    Pause,
    /// `U`: input values for a recipe set up with `I`.
    Data(DataPackage),
    /// `M`: a message for the controller's log.
    Text(TextMessage),
}

/// What the controller sends to a client.
#[derive(Clone, Debug, PartialEq)]
pub enum ServerMessage {
    /// `V`: whether the requested version is accepted.
    ProtocolVersion { accepted: bool },
    /// `v`: the controller's software version.
    ControllerVersion { major: u32, minor: u32, bugfix: u32, build: u32 },
    /// `O`: the output recipe id (0 when refused) and each variable's type.
    OutputSetup { recipe_id: u8, entries: Vec<RecipeEntry> },
    /// `I`: the input recipe id (0 when refused) and each variable's type.
    InputSetup { recipe_id: u8, entries: Vec<RecipeEntry> },
    /// `S`: whether streaming started.
    Start { accepted: bool },
    /// `P`: whether streaming paused.
    Pause { accepted: bool },
    /// `U`: output values of a recipe.
    Data(DataPackage),
    /// `M`: a message (errors and warnings included).
    Text(TextMessage),
}

pub(super) fn frame(kind: u8, payload: &[u8]) -> Result<Vec<u8>, DecodeError> {
    let len = HEADER_LEN + payload.len();
    if len > MAX_PACKET_LEN {
        return Err(DecodeError::TooLong(len));
    }
    let mut out = Vec::with_capacity(len);
    out.extend_from_slice(&(len as u16).to_be_bytes());
    out.push(kind);
    out.extend_from_slice(payload);
    Ok(out)
}

pub(super) fn text_payload(t: &TextMessage) -> Vec<u8> {
    let (m, s) = (truncate(&t.message, 255), truncate(&t.source, 255));
    let mut p = Vec::with_capacity(3 + m.len() + s.len());
    p.push(m.len() as u8);
    p.extend_from_slice(m.as_bytes());
    p.push(s.len() as u8);
    p.extend_from_slice(s.as_bytes());
    p.push(t.level as u8);
    p
}

pub(super) fn read_text(payload: &[u8]) -> Result<TextMessage, DecodeError> {
    let mut r = Reader::new(payload);
    let bad = |_: DecodeError| DecodeError::BadLength { kind: kind::TEXT_MESSAGE, len: payload.len() };
    let n = r.u8().map_err(bad)? as usize;
    let message = utf8(r.take(n).map_err(bad)?)?;
    let n = r.u8().map_err(bad)? as usize;
    let source = utf8(r.take(n).map_err(bad)?)?;
    let level = Level::from_u8(r.u8().map_err(bad)?)?;
    if r.remaining() != 0 {
        return Err(DecodeError::BadLength { kind: kind::TEXT_MESSAGE, len: payload.len() });
    }
    Ok(TextMessage { message, source, level })
}

pub(super) fn utf8(b: &[u8]) -> Result<String, DecodeError> {
    core::str::from_utf8(b).map(String::from).map_err(|_| DecodeError::NotUtf8)
}

/// A comma-separated list of variable names; each must be non-empty printable ASCII without commas.
/// One trailing comma is allowed: SDU's ur_rtde ends every list with one, and UR's controllers
/// accept it.
pub(super) fn read_names(b: &[u8]) -> Result<Vec<String>, DecodeError> {
    let s = core::str::from_utf8(b).map_err(|_| DecodeError::NotUtf8)?;
    let s = s.strip_suffix(',').unwrap_or(s);
    let names: Vec<String> = s.split(',').map(String::from).collect();
    if names.iter().any(|n| n.is_empty() || !n.bytes().all(|c| c.is_ascii_graphic())) {
        return Err(DecodeError::BadName);
    }
    Ok(names)
}

pub(super) fn write_names(names: &[String]) -> Vec<u8> {
    names.join(",").into_bytes()
}

pub(super) fn read_entries(b: &[u8]) -> Result<Vec<RecipeEntry>, DecodeError> {
    if b.is_empty() {
        return Ok(Vec::new());
    }
    let s = core::str::from_utf8(b).map_err(|_| DecodeError::NotUtf8)?;
    s.split(',').map(|t| RecipeEntry::from_name(t).ok_or_else(|| DecodeError::UnknownFieldType(t.into()))).collect()
}

pub(super) fn write_entries(entries: &[RecipeEntry]) -> Vec<u8> {
    entries.iter().map(|e| e.name()).collect::<Vec<_>>().join(",").into_bytes()
}

pub(super) fn accepted(kind: u8, payload: &[u8]) -> Result<bool, DecodeError> {
    match payload {
        [0] => Ok(false),
        [1] => Ok(true),
        [b] => Err(DecodeError::BadBool(*b)),
        _ => Err(DecodeError::BadLength { kind, len: payload.len() }),
    }
}

pub(super) fn empty(kind: u8, payload: &[u8]) -> Result<(), DecodeError> {
    if payload.is_empty() {
        Ok(())
    } else {
        Err(DecodeError::BadLength { kind, len: payload.len() })
    }
}

pub(super) fn data(payload: &[u8]) -> Result<DataPackage, DecodeError> {
    match payload.split_first() {
        Some((&recipe_id, rest)) => Ok(DataPackage { recipe_id, payload: rest.to_vec() }),
        None => Err(DecodeError::BadLength { kind: kind::DATA_PACKAGE, len: 0 }),
    }
}

pub(super) fn data_bytes(d: &DataPackage) -> Vec<u8> {
    let mut p = Vec::with_capacity(1 + d.payload.len());
    p.push(d.recipe_id);
    p.extend_from_slice(&d.payload);
    p
}

impl ClientMessage {
    /// The packet's type byte.
    pub fn kind(&self) -> u8 {
        match self {
            Self::RequestProtocolVersion(_) => kind::REQUEST_PROTOCOL_VERSION,
            Self::GetControllerVersion => kind::GET_URCONTROL_VERSION,
            Self::SetupOutputs { .. } => kind::SETUP_OUTPUTS,
            Self::SetupInputs { .. } => kind::SETUP_INPUTS,
            Self::Start => kind::START,
            Self::Pause => kind::PAUSE,
            Self::Data(_) => kind::DATA_PACKAGE,
            Self::Text(_) => kind::TEXT_MESSAGE,
        }
    }

    /// The whole packet, header included.
    pub fn encode(&self) -> Result<Vec<u8>, DecodeError> {
        let payload = match self {
            Self::RequestProtocolVersion(v) => v.to_be_bytes().to_vec(),
            Self::GetControllerVersion | Self::Start | Self::Pause => Vec::new(),
            Self::SetupOutputs { frequency, variables } => {
                let mut p = frequency.to_be_bytes().to_vec();
                p.extend_from_slice(&write_names(variables));
                p
            }
            Self::SetupInputs { variables } => write_names(variables),
            Self::Data(d) => data_bytes(d),
            Self::Text(t) => text_payload(t),
        };
        frame(self.kind(), &payload)
    }

    /// Decodes one packet from the front of `buf`; returns it and the bytes it used.
    pub fn decode(buf: &[u8]) -> Result<(ClientMessage, usize), DecodeError> {
        let (k, payload, used) = split_packet(buf)?;
        Ok((Self::decode_payload(k, payload)?, used))
    }

    /// Decodes the payload of a packet of type `k`.
    pub fn decode_payload(k: u8, payload: &[u8]) -> Result<ClientMessage, DecodeError> {
        let mut r = Reader::new(payload);
        let bad = || DecodeError::BadLength { kind: k, len: payload.len() };
        Ok(match k {
            kind::REQUEST_PROTOCOL_VERSION => {
                let v = r.u16().map_err(|_| bad())?;
                if r.remaining() != 0 {
                    return Err(bad());
                }
                Self::RequestProtocolVersion(v)
            }
            kind::GET_URCONTROL_VERSION => {
                empty(k, payload)?;
                Self::GetControllerVersion
            }
            kind::SETUP_OUTPUTS => {
                let frequency = r.f64().map_err(|_| bad())?;
                if !(frequency.is_finite() && frequency > 0.0) {
                    return Err(DecodeError::BadFrequency);
                }
                Self::SetupOutputs { frequency, variables: read_names(r.rest())? }
            }
            kind::SETUP_INPUTS => Self::SetupInputs { variables: read_names(payload)? },
            kind::START => {
                empty(k, payload)?;
                Self::Start
            }
            kind::PAUSE => {
                empty(k, payload)?;
                Self::Pause
            }
            kind::DATA_PACKAGE => Self::Data(data(payload)?),
            kind::TEXT_MESSAGE => Self::Text(read_text(payload)?),
            other => return Err(DecodeError::UnknownType(other)),
        })
    }
}

impl ServerMessage {
    /// The packet's type byte.
    pub fn kind(&self) -> u8 {
        match self {
            Self::ProtocolVersion { .. } => kind::REQUEST_PROTOCOL_VERSION,
            Self::ControllerVersion { .. } => kind::GET_URCONTROL_VERSION,
            Self::OutputSetup { .. } => kind::SETUP_OUTPUTS,
            Self::InputSetup { .. } => kind::SETUP_INPUTS,
            Self::Start { .. } => kind::START,
            Self::Pause { .. } => kind::PAUSE,
            Self::Data(_) => kind::DATA_PACKAGE,
            Self::Text(_) => kind::TEXT_MESSAGE,
        }
    }

    /// The whole packet, header included.
    pub fn encode(&self) -> Result<Vec<u8>, DecodeError> {
        let payload = match self {
            Self::ProtocolVersion { accepted } | Self::Start { accepted } | Self::Pause { accepted } => {
                vec![*accepted as u8]
            }
            Self::ControllerVersion { major, minor, bugfix, build } => {
                [major, minor, bugfix, build].iter().flat_map(|v| v.to_be_bytes()).collect()
            }
            Self::OutputSetup { recipe_id, entries } | Self::InputSetup { recipe_id, entries } => {
                let mut p = vec![*recipe_id];
                p.extend_from_slice(&write_entries(entries));
                p
            }
            Self::Data(d) => data_bytes(d),
            Self::Text(t) => text_payload(t),
        };
        frame(self.kind(), &payload)
    }

    /// Decodes one packet from the front of `buf`; returns it and the bytes it used.
    pub fn decode(buf: &[u8]) -> Result<(ServerMessage, usize), DecodeError> {
        let (k, payload, used) = split_packet(buf)?;
        Ok((Self::decode_payload(k, payload)?, used))
    }

    /// Decodes the payload of a packet of type `k`.
    pub fn decode_payload(k: u8, payload: &[u8]) -> Result<ServerMessage, DecodeError> {
        let mut r = Reader::new(payload);
        let bad = || DecodeError::BadLength { kind: k, len: payload.len() };
        Ok(match k {
            kind::REQUEST_PROTOCOL_VERSION => Self::ProtocolVersion { accepted: accepted(k, payload)? },
            kind::GET_URCONTROL_VERSION => {
                if payload.len() != 16 {
                    return Err(bad());
                }
                let (major, minor, bugfix, build) = (r.u32()?, r.u32()?, r.u32()?, r.u32()?);
                Self::ControllerVersion { major, minor, bugfix, build }
            }
            kind::SETUP_OUTPUTS | kind::SETUP_INPUTS => {
                let recipe_id = r.u8().map_err(|_| bad())?;
                let entries = read_entries(r.rest())?;
                if k == kind::SETUP_OUTPUTS {
                    Self::OutputSetup { recipe_id, entries }
                } else {
                    Self::InputSetup { recipe_id, entries }
                }
            }
            kind::START => Self::Start { accepted: accepted(k, payload)? },
            kind::PAUSE => Self::Pause { accepted: accepted(k, payload)? },
            kind::DATA_PACKAGE => Self::Data(data(payload)?),
            kind::TEXT_MESSAGE => Self::Text(read_text(payload)?),
            other => return Err(DecodeError::UnknownType(other)),
        })
    }
}
