//! A blocking RTDE client over TCP: protocol version negotiation (v2), controller
//! version, output and input recipes, start/pause, data packages, text messages.
//! Every wait has a timeout; every error is a [`ClientError`] that says what went wrong.
use crate::rtde::codec::{
    ClientMessage, DataPackage, DecodeError, Framer, Level, Recipe, RecipeEntry, ServerMessage, TextMessage, Value, PROTOCOL_VERSION,
};
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::string::{String, ToString};
use std::time::{Duration, Instant};
use std::vec::Vec;
use std::{fmt, format};

/// Why the client stopped.
#[derive(Debug)]
pub enum ClientError {
    /// The host could not be reached or resolved.
    Connect(String),
    /// The connection broke or was closed by the controller.
    ConnectionLost(String),
    /// No answer within the timeout.
    Timeout(&'static str),
    /// The controller sent bytes that are not RTDE.
    Protocol(DecodeError),
    /// The controller refused a request (`what` says which, `message` what it said).
    Refused { what: String, message: String },
    /// The controller does not speak protocol version 2.
    Version(u16),
}

impl fmt::Display for ClientError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Connect(e) => write!(f, "cannot connect: {e}"),
            Self::ConnectionLost(e) => write!(f, "connection to the controller lost: {e}"),
            Self::Timeout(what) => write!(f, "timed out waiting for {what}"),
            Self::Protocol(e) => write!(f, "controller sent a malformed packet: {e}"),
            Self::Refused { what, message } => write!(f, "controller refused {what}: {message}"),
            Self::Version(v) => write!(f, "controller does not accept RTDE protocol version {v}"),
        }
    }
}

impl std::error::Error for ClientError {}

/// The controller's software version.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ControllerVersion {
    pub major: u32,
    pub minor: u32,
    pub bugfix: u32,
    pub build: u32,
}

/// An RTDE connection.
pub struct RtdeClient {
    stream: TcpStream,
    framer: Framer,
    /// How long a request waits for its reply.
    pub timeout: Duration,
    /// Text messages the controller sent, oldest first.
    pub messages: Vec<TextMessage>,
    outputs: Option<Recipe>,
    inputs: Option<Recipe>,
    version: Option<ControllerVersion>,
}

impl RtdeClient {
    /// Connects and negotiates protocol version 2, then reads the controller version.
    pub fn connect(addr: impl ToSocketAddrs, timeout: Duration) -> Result<RtdeClient, ClientError> {
        let addrs: Vec<SocketAddr> = addr.to_socket_addrs().map_err(|e| ClientError::Connect(e.to_string()))?.collect();
        let mut last = String::from("no address");
        for a in addrs {
            match TcpStream::connect_timeout(&a, timeout) {
                Ok(stream) => {
                    stream.set_nodelay(true).map_err(|e| ClientError::Connect(e.to_string()))?;
                    let mut c = RtdeClient {
                        stream,
                        framer: Framer::new(),
                        timeout,
                        messages: Vec::new(),
                        outputs: None,
                        inputs: None,
                        version: None,
                    };
                    c.negotiate()?;
                    return Ok(c);
                }
                Err(e) => last = format!("{a}: {e}"),
            }
        }
        Err(ClientError::Connect(last))
    }

    fn negotiate(&mut self) -> Result<(), ClientError> {
        self.send(&ClientMessage::RequestProtocolVersion(PROTOCOL_VERSION))?;
        match self.reply(b'V', "the protocol version reply")? {
            ServerMessage::ProtocolVersion { accepted: true } => {}
            _ => return Err(ClientError::Version(PROTOCOL_VERSION)),
        }
        self.send(&ClientMessage::GetControllerVersion)?;
        if let ServerMessage::ControllerVersion { major, minor, bugfix, build } = self.reply(b'v', "the controller version")? {
            self.version = Some(ControllerVersion { major, minor, bugfix, build });
        }
        Ok(())
    }

    /// The controller's version (read at connection).
    pub fn controller_version(&self) -> Option<ControllerVersion> {
        self.version
    }

    /// Sends one message.
    pub fn send(&mut self, m: &ClientMessage) -> Result<(), ClientError> {
        let bytes = m.encode().map_err(ClientError::Protocol)?;
        self.stream.write_all(&bytes).map_err(|e| ClientError::ConnectionLost(e.to_string()))
    }

    /// Sends raw bytes (for tests of how a controller treats malformed input).
    pub fn send_raw(&mut self, bytes: &[u8]) -> Result<(), ClientError> {
        self.stream.write_all(bytes).map_err(|e| ClientError::ConnectionLost(e.to_string()))
    }

    /// The next message from the controller, waiting at most `timeout`.
    pub fn receive(&mut self, timeout: Duration) -> Result<ServerMessage, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            match self.framer.next_packet() {
                Ok(Some((k, payload))) => {
                    return ServerMessage::decode_payload(k, &payload).map_err(ClientError::Protocol);
                }
                Ok(None) => {}
                Err(e) => return Err(ClientError::Protocol(e)),
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(ClientError::Timeout("a packet from the controller"));
            }
            self.stream.set_read_timeout(Some(left)).map_err(|e| ClientError::ConnectionLost(e.to_string()))?;
            let mut buf = [0u8; 4096];
            match self.stream.read(&mut buf) {
                Ok(0) => return Err(ClientError::ConnectionLost("closed by the controller".into())),
                Ok(n) => self.framer.push(&buf[..n]),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Err(ClientError::Timeout("a packet from the controller"))
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(ClientError::ConnectionLost(e.to_string())),
            }
        }
    }

    /// Waits for the reply of type `kind`, keeping text messages and skipping data packages.
    fn reply(&mut self, kind: u8, what: &'static str) -> Result<ServerMessage, ClientError> {
        let deadline = Instant::now() + self.timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(ClientError::Timeout(what));
            }
            match self.receive(left) {
                Ok(ServerMessage::Text(t)) => self.messages.push(t),
                Ok(ServerMessage::Data(_)) => {}
                Ok(m) if m.kind() == kind => return Ok(m),
                Ok(_) => {}
                Err(ClientError::Timeout(_)) => return Err(ClientError::Timeout(what)),
                Err(e) => return Err(e),
            }
        }
    }

    fn last_error(&self) -> String {
        self.messages
            .iter()
            .rev()
            .find(|m| matches!(m.level, Level::Error | Level::Exception | Level::Warning))
            .map(|m| m.message.clone())
            .unwrap_or_else(|| "no reason given".into())
    }

    /// Sets up the output recipe: `variables` streamed at `frequency` Hz.
    pub fn setup_outputs(&mut self, frequency: f64, variables: &[String]) -> Result<Recipe, ClientError> {
        self.send(&ClientMessage::SetupOutputs { frequency, variables: variables.to_vec() })?;
        let ServerMessage::OutputSetup { recipe_id, entries } = self.reply(b'O', "the output recipe")? else {
            unreachable!("reply returns the asked kind")
        };
        let recipe = self.recipe(recipe_id, variables, &entries, "the output recipe")?;
        self.outputs = Some(recipe.clone());
        Ok(recipe)
    }

    /// Sets up the input recipe: the variables the client will write.
    pub fn setup_inputs(&mut self, variables: &[String]) -> Result<Recipe, ClientError> {
        self.send(&ClientMessage::SetupInputs { variables: variables.to_vec() })?;
        let ServerMessage::InputSetup { recipe_id, entries } = self.reply(b'I', "the input recipe")? else {
            unreachable!("reply returns the asked kind")
        };
        let recipe = self.recipe(recipe_id, variables, &entries, "the input recipe")?;
        self.inputs = Some(recipe.clone());
        Ok(recipe)
    }

    fn recipe(&self, id: u8, names: &[String], entries: &[RecipeEntry], what: &str) -> Result<Recipe, ClientError> {
        let refused = |message: String| ClientError::Refused { what: what.into(), message };
        if id == 0 {
            return Err(refused(self.last_error()));
        }
        if entries.len() != names.len() {
            return Err(refused(format!("{} types for {} variables", entries.len(), names.len())));
        }
        let mut types = Vec::with_capacity(entries.len());
        for (n, e) in names.iter().zip(entries) {
            match e {
                RecipeEntry::Field(t) => types.push(*t),
                RecipeEntry::NotFound => return Err(refused(format!("variable '{n}' not found"))),
                RecipeEntry::InUse => return Err(refused(format!("variable '{n}' is in use by another client"))),
            }
        }
        Ok(Recipe { id, names: names.to_vec(), types })
    }

    /// Starts streaming.
    pub fn start(&mut self) -> Result<(), ClientError> {
        self.send(&ClientMessage::Start)?;
        match self.reply(b'S', "the start reply")? {
            ServerMessage::Start { accepted: true } => Ok(()),
            _ => Err(ClientError::Refused { what: "start".into(), message: self.last_error() }),
        }
    }

    /// Pauses streaming.
    pub fn pause(&mut self) -> Result<(), ClientError> {
        self.send(&ClientMessage::Pause)?;
        match self.reply(b'P', "the pause reply")? {
            ServerMessage::Pause { accepted: true } => Ok(()),
            _ => Err(ClientError::Refused { what: "pause".into(), message: self.last_error() }),
        }
    }

    /// The next output data package, unpacked; text messages met on the way are kept.
    pub fn receive_outputs(&mut self, timeout: Duration) -> Result<Vec<Value>, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let m = self.receive(left)?;
            if let Some(values) = self.outputs_of(m)? {
                return Ok(values);
            }
        }
    }

    /// An output data package's values; a text message is kept and any other message skipped
    /// (`None` for both).
    fn outputs_of(&mut self, m: ServerMessage) -> Result<Option<Vec<Value>>, ClientError> {
        match m {
            ServerMessage::Data(d) => {
                let r = self.outputs.as_ref().ok_or(ClientError::Protocol(DecodeError::UnknownRecipe(d.recipe_id)))?;
                r.unpack(&d).map(Some).map_err(ClientError::Protocol)
            }
            ServerMessage::Text(t) => {
                self.messages.push(t);
                Ok(None)
            }
            _ => Ok(None),
        }
    }

    /// The newest output data package: waits for one as [`receive_outputs`](Self::receive_outputs)
    /// does, then takes every package that has already arrived and returns the last, with how
    /// many older ones it skipped. A control loop that fell behind answers the current state
    /// once; answering every stale state would send a burst of setpoints that the controller
    /// reads within one cycle, a jump its speed check stops the arm for.
    pub fn receive_latest_outputs(&mut self, timeout: Duration) -> Result<(Vec<Value>, usize), ClientError> {
        let mut latest = self.receive_outputs(timeout)?;
        let mut skipped = 0;
        loop {
            while let Some(values) = self.framed_outputs()? {
                latest = values;
                skipped += 1;
            }
            if !self.read_ready_bytes()? {
                return Ok((latest, skipped));
            }
        }
    }

    /// The next output package among the packets already framed, if any (text messages are kept).
    fn framed_outputs(&mut self) -> Result<Option<Vec<Value>>, ClientError> {
        while let Some((k, payload)) = self.framer.next_packet().map_err(ClientError::Protocol)? {
            let m = ServerMessage::decode_payload(k, &payload).map_err(ClientError::Protocol)?;
            if let Some(values) = self.outputs_of(m)? {
                return Ok(Some(values));
            }
        }
        Ok(None)
    }

    /// Reads the bytes already waiting on the socket without blocking; false if there were none.
    fn read_ready_bytes(&mut self) -> Result<bool, ClientError> {
        let lost = |e: std::io::Error| ClientError::ConnectionLost(e.to_string());
        self.stream.set_nonblocking(true).map_err(lost)?;
        let mut buf = [0u8; 4096];
        let got = self.stream.read(&mut buf);
        self.stream.set_nonblocking(false).map_err(lost)?;
        match got {
            Ok(0) => Err(ClientError::ConnectionLost("closed by the controller".into())),
            Ok(n) => {
                self.framer.push(&buf[..n]);
                Ok(true)
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => Ok(false),
            Err(e) => Err(lost(e)),
        }
    }

    /// Sends the input values (in input recipe order).
    pub fn send_inputs(&mut self, values: &[Value]) -> Result<(), ClientError> {
        let r = self.inputs.as_ref().ok_or(ClientError::Refused { what: "inputs".into(), message: "no input recipe set up".into() })?;
        let d: DataPackage = r.pack(values).map_err(ClientError::Protocol)?;
        self.send(&ClientMessage::Data(d))
    }

    /// Sends a text message to the controller's log.
    pub fn log(&mut self, level: Level, message: &str) -> Result<(), ClientError> {
        self.send(&ClientMessage::Text(TextMessage::new(level, "istar", message)))
    }

    /// Closes the connection.
    pub fn close(self) {
        let _ = self.stream.shutdown(std::net::Shutdown::Both);
    }
}
