//! The RTDE wire format (protocol version 2), both directions, without `std`.
//!
//! Every packet is `uint16 size` (the whole packet, header included) · `uint8 type` ·
//! payload, big-endian. The same type byte carries a different payload from client to
//! controller than back, so there are two message enums: [`ClientMessage`] (what a client
//! sends) and [`ServerMessage`] (what the controller sends). Data packages carry their
//! fields packed in the order and types of a recipe; [`Recipe`] packs and unpacks them.
//!
//! Decoding never panics and never allocates more than the packet it reads (at most
//! 65,535 bytes): every length comes from the packet itself.
use crate::prelude::*;
use core::fmt;

/// The controller's RTDE TCP port.
pub const RTDE_PORT: u16 = 30004;
/// The protocol version this codec speaks.
pub const PROTOCOL_VERSION: u16 = 2;
/// Bytes of the packet header (size and type).
pub const HEADER_LEN: usize = 3;
/// Largest packet the 16-bit size field allows.
pub const MAX_PACKET_LEN: usize = u16::MAX as usize;

/// Packet type bytes.
pub mod kind {
    /// `V`: request protocol version.
    pub const REQUEST_PROTOCOL_VERSION: u8 = b'V';
    /// `v`: get controller version.
    pub const GET_URCONTROL_VERSION: u8 = b'v';
    /// `M`: text message.
    pub const TEXT_MESSAGE: u8 = b'M';
    /// `U`: data package.
    pub const DATA_PACKAGE: u8 = b'U';
    /// `O`: control package setup outputs.
    pub const SETUP_OUTPUTS: u8 = b'O';
    /// `I`: control package setup inputs.
    pub const SETUP_INPUTS: u8 = b'I';
    /// `S`: control package start.
    pub const START: u8 = b'S';
    /// `P`: control package pause.
    pub const PAUSE: u8 = b'P';
}

/// The type of one recipe field.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FieldType {
    Bool,
    Uint8,
    Uint32,
    Uint64,
    Int32,
    Double,
    Vector3d,
    Vector6d,
    Vector6Int32,
    Vector6Uint32,
}

impl FieldType {
    /// Every field type.
    pub const ALL: [FieldType; 10] = [
        FieldType::Bool,
        FieldType::Uint8,
        FieldType::Uint32,
        FieldType::Uint64,
        FieldType::Int32,
        FieldType::Double,
        FieldType::Vector3d,
        FieldType::Vector6d,
        FieldType::Vector6Int32,
        FieldType::Vector6Uint32,
    ];

    /// The name RTDE uses in recipe replies.
    pub fn name(self) -> &'static str {
        match self {
            FieldType::Bool => "BOOL",
            FieldType::Uint8 => "UINT8",
            FieldType::Uint32 => "UINT32",
            FieldType::Uint64 => "UINT64",
            FieldType::Int32 => "INT32",
            FieldType::Double => "DOUBLE",
            FieldType::Vector3d => "VECTOR3D",
            FieldType::Vector6d => "VECTOR6D",
            FieldType::Vector6Int32 => "VECTOR6INT32",
            FieldType::Vector6Uint32 => "VECTOR6UINT32",
        }
    }

    /// The type of an RTDE type name.
    pub fn from_name(name: &str) -> Option<FieldType> {
        FieldType::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Bytes on the wire.
    pub fn size(self) -> usize {
        match self {
            FieldType::Bool | FieldType::Uint8 => 1,
            FieldType::Uint32 | FieldType::Int32 => 4,
            FieldType::Uint64 | FieldType::Double => 8,
            FieldType::Vector3d => 24,
            FieldType::Vector6d => 48,
            FieldType::Vector6Int32 | FieldType::Vector6Uint32 => 24,
        }
    }
}

/// One field's value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    Bool(bool),
    Uint8(u8),
    Uint32(u32),
    Uint64(u64),
    Int32(i32),
    Double(f64),
    Vector3d([f64; 3]),
    Vector6d([f64; 6]),
    Vector6Int32([i32; 6]),
    Vector6Uint32([u32; 6]),
}

impl Value {
    /// The value's field type.
    pub fn field_type(&self) -> FieldType {
        match self {
            Value::Bool(_) => FieldType::Bool,
            Value::Uint8(_) => FieldType::Uint8,
            Value::Uint32(_) => FieldType::Uint32,
            Value::Uint64(_) => FieldType::Uint64,
            Value::Int32(_) => FieldType::Int32,
            Value::Double(_) => FieldType::Double,
            Value::Vector3d(_) => FieldType::Vector3d,
            Value::Vector6d(_) => FieldType::Vector6d,
            Value::Vector6Int32(_) => FieldType::Vector6Int32,
            Value::Vector6Uint32(_) => FieldType::Vector6Uint32,
        }
    }

    /// A zero of a field type.
    pub fn zero(t: FieldType) -> Value {
        match t {
            FieldType::Bool => Value::Bool(false),
            FieldType::Uint8 => Value::Uint8(0),
            FieldType::Uint32 => Value::Uint32(0),
            FieldType::Uint64 => Value::Uint64(0),
            FieldType::Int32 => Value::Int32(0),
            FieldType::Double => Value::Double(0.0),
            FieldType::Vector3d => Value::Vector3d([0.0; 3]),
            FieldType::Vector6d => Value::Vector6d([0.0; 6]),
            FieldType::Vector6Int32 => Value::Vector6Int32([0; 6]),
            FieldType::Vector6Uint32 => Value::Vector6Uint32([0; 6]),
        }
    }

    /// As a double, if it is one.
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Double(v) => Some(v),
            _ => None,
        }
    }

    /// As an integer, for any integer or boolean type.
    pub fn as_i64(&self) -> Option<i64> {
        match *self {
            Value::Bool(b) => Some(b as i64),
            Value::Uint8(v) => Some(v as i64),
            Value::Uint32(v) => Some(v as i64),
            Value::Uint64(v) => i64::try_from(v).ok(),
            Value::Int32(v) => Some(v as i64),
            _ => None,
        }
    }

    /// As six doubles, if it is a `VECTOR6D`.
    pub fn as_vector6d(&self) -> Option<[f64; 6]> {
        match *self {
            Value::Vector6d(v) => Some(v),
            _ => None,
        }
    }

    fn write(&self, out: &mut Vec<u8>) {
        match *self {
            Value::Bool(b) => out.push(b as u8),
            Value::Uint8(v) => out.push(v),
            Value::Uint32(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Uint64(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Int32(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Double(v) => out.extend_from_slice(&v.to_be_bytes()),
            Value::Vector3d(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6d(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6Int32(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Value::Vector6Uint32(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
        }
    }

    fn read(t: FieldType, r: &mut Reader<'_>) -> Result<Value, DecodeError> {
        Ok(match t {
            FieldType::Bool => match r.u8()? {
                0 => Value::Bool(false),
                1 => Value::Bool(true),
                other => return Err(DecodeError::BadBool(other)),
            },
            FieldType::Uint8 => Value::Uint8(r.u8()?),
            FieldType::Uint32 => Value::Uint32(r.u32()?),
            FieldType::Uint64 => Value::Uint64(r.u64()?),
            FieldType::Int32 => Value::Int32(r.u32()? as i32),
            FieldType::Double => Value::Double(r.f64()?),
            FieldType::Vector3d => Value::Vector3d([r.f64()?, r.f64()?, r.f64()?]),
            FieldType::Vector6d => Value::Vector6d([r.f64()?, r.f64()?, r.f64()?, r.f64()?, r.f64()?, r.f64()?]),
            FieldType::Vector6Int32 => {
                let mut v = [0i32; 6];
                for x in &mut v {
                    *x = r.u32()? as i32;
                }
                Value::Vector6Int32(v)
            }
            FieldType::Vector6Uint32 => {
                let mut v = [0u32; 6];
                for x in &mut v {
                    *x = r.u32()?;
                }
                Value::Vector6Uint32(v)
            }
        })
    }
}

/// One entry of a recipe reply: the variable's type, or why it cannot be had.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecipeEntry {
    Field(FieldType),
    /// The controller does not know the variable.
    NotFound,
    /// An input the controller already gave to another client.
    InUse,
}

impl RecipeEntry {
    fn name(self) -> &'static str {
        match self {
            RecipeEntry::Field(t) => t.name(),
            RecipeEntry::NotFound => "NOT_FOUND",
            RecipeEntry::InUse => "IN_USE",
        }
    }

    fn from_name(s: &str) -> Option<RecipeEntry> {
        match s {
            "NOT_FOUND" => Some(RecipeEntry::NotFound),
            "IN_USE" => Some(RecipeEntry::InUse),
            other => FieldType::from_name(other).map(RecipeEntry::Field),
        }
    }
}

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
    fn from_u8(v: u8) -> Result<Level, DecodeError> {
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

fn truncate(s: &str, max: usize) -> &str {
    if s.len() <= max {
        return s;
    }
    let mut end = max;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

/// A data package (`U`): a recipe id and the fields packed as that recipe says.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DataPackage {
    pub recipe_id: u8,
    /// Packed field bytes; [`Recipe::unpack`] reads them.
    pub payload: Vec<u8>,
}

/// A recipe: the ordered field types of the data packages of one recipe id.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Recipe {
    pub id: u8,
    pub names: Vec<String>,
    pub types: Vec<FieldType>,
}

impl Recipe {
    /// Bytes of one packed data package payload (without the recipe id).
    pub fn payload_len(&self) -> usize {
        self.types.iter().map(|t| t.size()).sum()
    }

    /// Index of a variable.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Packs values into a data package; every value must have its field's type.
    pub fn pack(&self, values: &[Value]) -> Result<DataPackage, DecodeError> {
        if values.len() != self.types.len() {
            return Err(DecodeError::RecipeMismatch { expected: self.types.len(), got: values.len() });
        }
        let mut payload = Vec::with_capacity(self.payload_len());
        for (i, (v, t)) in values.iter().zip(&self.types).enumerate() {
            if v.field_type() != *t {
                return Err(DecodeError::WrongFieldType { index: i, expected: t.name(), got: v.field_type().name() });
            }
            v.write(&mut payload);
        }
        Ok(DataPackage { recipe_id: self.id, payload })
    }

    /// Unpacks a data package of this recipe.
    pub fn unpack(&self, data: &DataPackage) -> Result<Vec<Value>, DecodeError> {
        if data.recipe_id != self.id {
            return Err(DecodeError::UnknownRecipe(data.recipe_id));
        }
        if data.payload.len() != self.payload_len() {
            return Err(DecodeError::PayloadLength { expected: self.payload_len(), got: data.payload.len() });
        }
        let mut r = Reader::new(&data.payload);
        self.types.iter().map(|t| Value::read(*t, &mut r)).collect()
    }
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

/// Why bytes are not a valid packet.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// More bytes are needed (`needed` in all, header included, when known).
    Incomplete {
        needed: usize,
    },
    /// The size field is below the header size: the stream cannot be re-synchronised.
    BadSize(u16),
    /// A packet type byte this protocol does not have.
    UnknownType(u8),
    /// The payload of a packet type has the wrong length.
    BadLength {
        kind: u8,
        len: usize,
    },
    /// A string is not UTF-8.
    NotUtf8,
    /// A variable name list is empty or holds an empty or non-printable name.
    BadName,
    /// A recipe reply names a type this protocol does not have.
    UnknownFieldType(String),
    /// A `BOOL` byte other than 0 or 1.
    BadBool(u8),
    /// A text message level above 3.
    BadLevel(u8),
    /// The frequency is not a finite positive number.
    BadFrequency,
    /// A data package for a recipe id that was not set up.
    UnknownRecipe(u8),
    /// A data package whose payload does not fit its recipe.
    PayloadLength {
        expected: usize,
        got: usize,
    },
    /// Values given to [`Recipe::pack`] do not match the recipe.
    RecipeMismatch {
        expected: usize,
        got: usize,
    },
    WrongFieldType {
        index: usize,
        expected: &'static str,
        got: &'static str,
    },
    /// The packet would exceed 65,535 bytes.
    TooLong(usize),
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Incomplete { needed } => write!(f, "incomplete packet ({needed} bytes needed)"),
            Self::BadSize(s) => write!(f, "packet size {s} is below the 3-byte header"),
            Self::UnknownType(t) => write!(f, "unknown packet type 0x{t:02x}"),
            Self::BadLength { kind, len } => {
                write!(f, "packet '{}' has a {len}-byte payload, which is not valid", *kind as char)
            }
            Self::NotUtf8 => write!(f, "a string is not UTF-8"),
            Self::BadName => write!(f, "a variable list is empty or holds an empty or non-printable name"),
            Self::UnknownFieldType(s) => write!(f, "unknown field type '{s}'"),
            Self::BadBool(b) => write!(f, "BOOL field holds {b}, not 0 or 1"),
            Self::BadLevel(l) => write!(f, "text message level {l} is not 0-3"),
            Self::BadFrequency => write!(f, "output frequency is not a finite positive number"),
            Self::UnknownRecipe(id) => write!(f, "data package for recipe {id}, which was not set up"),
            Self::PayloadLength { expected, got } => {
                write!(f, "data package has {got} payload bytes, its recipe needs {expected}")
            }
            Self::RecipeMismatch { expected, got } => write!(f, "{got} values for a recipe of {expected} fields"),
            Self::WrongFieldType { index, expected, got } => {
                write!(f, "field {index} is {got}, the recipe says {expected}")
            }
            Self::TooLong(n) => write!(f, "packet of {n} bytes exceeds 65535"),
        }
    }
}

/// A bounds-checked big-endian reader.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], DecodeError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.buf.len());
        let end = end.ok_or(DecodeError::Incomplete { needed: self.pos + n })?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    fn u8(&mut self) -> Result<u8, DecodeError> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, DecodeError> {
        Ok(u16::from_be_bytes(self.array()?))
    }
    fn u32(&mut self) -> Result<u32, DecodeError> {
        Ok(u32::from_be_bytes(self.array()?))
    }
    fn u64(&mut self) -> Result<u64, DecodeError> {
        Ok(u64::from_be_bytes(self.array()?))
    }
    fn f64(&mut self) -> Result<f64, DecodeError> {
        Ok(f64::from_be_bytes(self.array()?))
    }
    fn rest(&mut self) -> &'a [u8] {
        let s = &self.buf[self.pos..];
        self.pos = self.buf.len();
        s
    }
    fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }
}

/// Splits a packet off the front of `buf`: its type byte and payload, and the bytes used.
/// [`DecodeError::Incomplete`] means more bytes are needed; [`DecodeError::BadSize`] that
/// the stream is not RTDE (nothing after it can be framed).
pub fn split_packet(buf: &[u8]) -> Result<(u8, &[u8], usize), DecodeError> {
    if buf.len() < HEADER_LEN {
        return Err(DecodeError::Incomplete { needed: HEADER_LEN });
    }
    let size = u16::from_be_bytes([buf[0], buf[1]]);
    if (size as usize) < HEADER_LEN {
        return Err(DecodeError::BadSize(size));
    }
    let size = size as usize;
    if buf.len() < size {
        return Err(DecodeError::Incomplete { needed: size });
    }
    Ok((buf[2], &buf[HEADER_LEN..size], size))
}

fn frame(kind: u8, payload: &[u8]) -> Result<Vec<u8>, DecodeError> {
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

fn text_payload(t: &TextMessage) -> Vec<u8> {
    let (m, s) = (truncate(&t.message, 255), truncate(&t.source, 255));
    let mut p = Vec::with_capacity(3 + m.len() + s.len());
    p.push(m.len() as u8);
    p.extend_from_slice(m.as_bytes());
    p.push(s.len() as u8);
    p.extend_from_slice(s.as_bytes());
    p.push(t.level as u8);
    p
}

fn read_text(payload: &[u8]) -> Result<TextMessage, DecodeError> {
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

fn utf8(b: &[u8]) -> Result<String, DecodeError> {
    core::str::from_utf8(b).map(String::from).map_err(|_| DecodeError::NotUtf8)
}

/// A comma-separated list of variable names; each must be non-empty printable ASCII without commas.
/// One trailing comma is allowed: SDU's ur_rtde ends every list with one, and UR's controllers
/// accept it.
fn read_names(b: &[u8]) -> Result<Vec<String>, DecodeError> {
    let s = core::str::from_utf8(b).map_err(|_| DecodeError::NotUtf8)?;
    let s = s.strip_suffix(',').unwrap_or(s);
    let names: Vec<String> = s.split(',').map(String::from).collect();
    if names.iter().any(|n| n.is_empty() || !n.bytes().all(|c| c.is_ascii_graphic())) {
        return Err(DecodeError::BadName);
    }
    Ok(names)
}

fn write_names(names: &[String]) -> Vec<u8> {
    names.join(",").into_bytes()
}

fn read_entries(b: &[u8]) -> Result<Vec<RecipeEntry>, DecodeError> {
    if b.is_empty() {
        return Ok(Vec::new());
    }
    let s = core::str::from_utf8(b).map_err(|_| DecodeError::NotUtf8)?;
    s.split(',').map(|t| RecipeEntry::from_name(t).ok_or_else(|| DecodeError::UnknownFieldType(t.into()))).collect()
}

fn write_entries(entries: &[RecipeEntry]) -> Vec<u8> {
    entries.iter().map(|e| e.name()).collect::<Vec<_>>().join(",").into_bytes()
}

fn accepted(kind: u8, payload: &[u8]) -> Result<bool, DecodeError> {
    match payload {
        [0] => Ok(false),
        [1] => Ok(true),
        [b] => Err(DecodeError::BadBool(*b)),
        _ => Err(DecodeError::BadLength { kind, len: payload.len() }),
    }
}

fn empty(kind: u8, payload: &[u8]) -> Result<(), DecodeError> {
    if payload.is_empty() {
        Ok(())
    } else {
        Err(DecodeError::BadLength { kind, len: payload.len() })
    }
}

fn data(payload: &[u8]) -> Result<DataPackage, DecodeError> {
    match payload.split_first() {
        Some((&recipe_id, rest)) => Ok(DataPackage { recipe_id, payload: rest.to_vec() }),
        None => Err(DecodeError::BadLength { kind: kind::DATA_PACKAGE, len: 0 }),
    }
}

fn data_bytes(d: &DataPackage) -> Vec<u8> {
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

/// Accumulates bytes from a stream and yields whole packets (type byte and payload).
/// Holds at most one packet's worth of bytes (65,535) plus what one read added.
#[derive(Default, Debug)]
pub struct Framer {
    buf: Vec<u8>,
}

impl Framer {
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends bytes read from the stream.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next whole packet, if one is there: `Ok(None)` asks for more bytes;
    /// `Err(BadSize)` means the stream cannot be framed any more.
    pub fn next_packet(&mut self) -> Result<Option<(u8, Vec<u8>)>, DecodeError> {
        match split_packet(&self.buf) {
            Ok((k, payload, used)) => {
                let payload = payload.to_vec();
                self.buf.drain(..used);
                Ok(Some((k, payload)))
            }
            Err(DecodeError::Incomplete { .. }) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Bytes held that do not yet form a packet.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn byte_exact_packets_of_the_rtde_guide() {
        // Request protocol version 2: size 5, 'V', 0x0002.
        assert_eq!(ClientMessage::RequestProtocolVersion(2).encode().unwrap(), [0, 5, b'V', 0, 2]);
        assert_eq!(ClientMessage::GetControllerVersion.encode().unwrap(), [0, 3, b'v']);
        assert_eq!(ClientMessage::Start.encode().unwrap(), [0, 3, b'S']);
        assert_eq!(ClientMessage::Pause.encode().unwrap(), [0, 3, b'P']);
        let setup = ClientMessage::SetupOutputs { frequency: 125.0, variables: vec!["timestamp".into(), "actual_q".into()] };
        let mut want = vec![0, 3 + 8 + 18, b'O'];
        want.extend_from_slice(&125.0f64.to_be_bytes());
        want.extend_from_slice(b"timestamp,actual_q");
        assert_eq!(setup.encode().unwrap(), want);
        let reply = ServerMessage::OutputSetup {
            recipe_id: 1,
            entries: vec![RecipeEntry::Field(FieldType::Double), RecipeEntry::Field(FieldType::Vector6d)],
        };
        assert_eq!(reply.encode().unwrap(), [&[0u8, 19, b'O', 1][..], b"DOUBLE,VECTOR6D"].concat());
        assert_eq!(ServerMessage::ProtocolVersion { accepted: true }.encode().unwrap(), [0, 4, b'V', 1]);
        let v = ServerMessage::ControllerVersion { major: 3, minor: 15, bugfix: 7, build: 106331 };
        let bytes = v.encode().unwrap();
        assert_eq!(bytes.len(), 19);
        assert_eq!(&bytes[..7], &[0, 19, b'v', 0, 0, 0, 3]);
        assert_eq!(ServerMessage::decode(&bytes).unwrap(), (v, 19));
    }

    #[test]
    fn recipes_pack_and_unpack() {
        let recipe = Recipe {
            id: 2,
            names: vec!["a".into(), "b".into(), "c".into()],
            types: vec![FieldType::Int32, FieldType::Vector6d, FieldType::Bool],
        };
        let vals = [Value::Int32(-7), Value::Vector6d([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), Value::Bool(true)];
        let d = recipe.pack(&vals).unwrap();
        assert_eq!(d.payload.len(), 4 + 48 + 1);
        assert_eq!(&d.payload[..4], &(-7i32).to_be_bytes());
        assert_eq!(recipe.unpack(&d).unwrap(), vals);
        assert!(matches!(recipe.pack(&vals[..2]), Err(DecodeError::RecipeMismatch { .. })));
        let short = DataPackage { recipe_id: 2, payload: d.payload[..10].to_vec() };
        assert_eq!(recipe.unpack(&short), Err(DecodeError::PayloadLength { expected: 53, got: 10 }));
        let mut bad_bool = d.clone();
        *bad_bool.payload.last_mut().unwrap() = 2;
        assert_eq!(recipe.unpack(&bad_bool), Err(DecodeError::BadBool(2)));
    }

    #[test]
    fn malformed_packets_refused_with_reasons() {
        assert_eq!(ClientMessage::decode(&[0, 2, b'V']), Err(DecodeError::BadSize(2)));
        assert_eq!(ClientMessage::decode(&[0, 3, b'X']), Err(DecodeError::UnknownType(b'X')));
        assert_eq!(ClientMessage::decode(&[0, 4, b'S', 0]), Err(DecodeError::BadLength { kind: b'S', len: 1 }));
        assert_eq!(ClientMessage::decode(&[0, 9, b'V']), Err(DecodeError::Incomplete { needed: 9 }));
        assert_eq!(ClientMessage::decode(&[0, 4, b'I', b',']), Err(DecodeError::BadName));
        assert_eq!(ClientMessage::decode(b"\0\x07Ia,,b"), Err(DecodeError::BadName));
        // ur_rtde's lists end with a comma; the names are the same as without it.
        assert_eq!(
            ClientMessage::decode(b"\0\x09Iab,cd,"),
            Ok((ClientMessage::SetupInputs { variables: vec!["ab".into(), "cd".into()] }, 9))
        );
        let mut nan = vec![0, 12, b'O'];
        nan.extend_from_slice(&f64::NAN.to_be_bytes());
        nan.push(b'x');
        assert_eq!(ClientMessage::decode(&nan), Err(DecodeError::BadFrequency));
        assert!(ServerMessage::decode(&[0, 4, b'O', 1,]).is_ok());
        assert!(matches!(ServerMessage::decode(&[0, 7, b'O', 1, b'F', b'O', b'O']), Err(DecodeError::UnknownFieldType(_))));
        let long = "é".repeat(200);
        let t = TextMessage::new(Level::Info, "x", &long);
        assert!(t.message.len() <= 255 && t.message.is_char_boundary(t.message.len()));
    }

    #[test]
    fn framer_splits_a_stream() {
        let mut bytes = ClientMessage::Start.encode().unwrap();
        bytes.extend(ClientMessage::RequestProtocolVersion(2).encode().unwrap());
        let mut f = Framer::new();
        f.push(&bytes[..4]);
        assert_eq!(f.next_packet().unwrap(), Some((b'S', vec![])));
        assert_eq!(f.next_packet().unwrap(), None);
        f.push(&bytes[4..]);
        assert_eq!(f.next_packet().unwrap(), Some((b'V', vec![0, 2])));
        assert_eq!(f.pending(), 0);
    }

    fn name() -> impl Strategy<Value = String> {
        "[a-z_0-9]{1,24}"
    }

    fn text() -> impl Strategy<Value = TextMessage> {
        ("\\PC{0,60}", "\\PC{0,20}", 0u8..4).prop_map(|(m, s, l)| TextMessage::new(Level::from_u8(l).unwrap(), &s, &m))
    }

    fn data_pkg() -> impl Strategy<Value = DataPackage> {
        (any::<u8>(), proptest::collection::vec(any::<u8>(), 0..300)).prop_map(|(recipe_id, payload)| DataPackage { recipe_id, payload })
    }

    fn client() -> impl Strategy<Value = ClientMessage> {
        prop_oneof![
            any::<u16>().prop_map(ClientMessage::RequestProtocolVersion),
            Just(ClientMessage::GetControllerVersion),
            (1e-3f64..1e4, proptest::collection::vec(name(), 1..20))
                .prop_map(|(frequency, variables)| ClientMessage::SetupOutputs { frequency, variables }),
            proptest::collection::vec(name(), 1..20).prop_map(|variables| ClientMessage::SetupInputs { variables }),
            Just(ClientMessage::Start),
            Just(ClientMessage::Pause),
            data_pkg().prop_map(ClientMessage::Data),
            text().prop_map(ClientMessage::Text),
        ]
    }

    fn entry() -> impl Strategy<Value = RecipeEntry> {
        prop_oneof![(0usize..10).prop_map(|i| RecipeEntry::Field(FieldType::ALL[i])), Just(RecipeEntry::NotFound), Just(RecipeEntry::InUse),]
    }

    fn server() -> impl Strategy<Value = ServerMessage> {
        prop_oneof![
            any::<bool>().prop_map(|accepted| ServerMessage::ProtocolVersion { accepted }),
            any::<[u32; 4]>().prop_map(|[major, minor, bugfix, build]| ServerMessage::ControllerVersion { major, minor, bugfix, build }),
            (any::<u8>(), proptest::collection::vec(entry(), 0..20))
                .prop_map(|(recipe_id, entries)| ServerMessage::OutputSetup { recipe_id, entries }),
            (any::<u8>(), proptest::collection::vec(entry(), 0..20))
                .prop_map(|(recipe_id, entries)| ServerMessage::InputSetup { recipe_id, entries }),
            any::<bool>().prop_map(|accepted| ServerMessage::Start { accepted }),
            any::<bool>().prop_map(|accepted| ServerMessage::Pause { accepted }),
            data_pkg().prop_map(ServerMessage::Data),
            text().prop_map(ServerMessage::Text),
        ]
    }

    fn value() -> impl Strategy<Value = Value> {
        let f = || any::<f64>().prop_filter("not NaN", |v| !v.is_nan());
        prop_oneof![
            any::<bool>().prop_map(Value::Bool),
            any::<u8>().prop_map(Value::Uint8),
            any::<u32>().prop_map(Value::Uint32),
            any::<u64>().prop_map(Value::Uint64),
            any::<i32>().prop_map(Value::Int32),
            f().prop_map(Value::Double),
            proptest::array::uniform3(f()).prop_map(Value::Vector3d),
            proptest::array::uniform6(f()).prop_map(Value::Vector6d),
            any::<[i32; 6]>().prop_map(Value::Vector6Int32),
            any::<[u32; 6]>().prop_map(Value::Vector6Uint32),
        ]
    }

    proptest! {
        #[test]
        fn client_messages_round_trip(m in client()) {
            let bytes = m.encode().unwrap();
            prop_assert_eq!(ClientMessage::decode(&bytes).unwrap(), (m, bytes.len()));
        }

        #[test]
        fn server_messages_round_trip(m in server()) {
            let bytes = m.encode().unwrap();
            prop_assert_eq!(ServerMessage::decode(&bytes).unwrap(), (m, bytes.len()));
        }

        #[test]
        fn every_field_type_round_trips_through_a_recipe(vals in proptest::collection::vec(value(), 1..30), id in any::<u8>()) {
            let recipe = Recipe { id, names: (0..vals.len()).map(|i| format!("v{i}")).collect(), types: vals.iter().map(|v| v.field_type()).collect() };
            let d = recipe.pack(&vals).unwrap();
            let (back, _) = ServerMessage::decode(&ServerMessage::Data(d.clone()).encode().unwrap()).unwrap();
            prop_assert_eq!(back, ServerMessage::Data(d.clone()));
            prop_assert_eq!(recipe.unpack(&d).unwrap(), vals);
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            let _ = ClientMessage::decode(&bytes);
            let _ = ServerMessage::decode(&bytes);
            let mut f = Framer::new();
            f.push(&bytes);
            while let Ok(Some((k, p))) = f.next_packet() {
                let _ = ClientMessage::decode_payload(k, &p);
                let _ = ServerMessage::decode_payload(k, &p);
            }
        }
    }
}
