//! One RTDE client's connection: negotiation, recipes, start and pause, input packages.
use super::*;

pub(super) struct Session {
    pub(super) id: u64,
    pub(super) writer: Mutex<Outlet>,
    pub(super) state: Mutex<SessionState>,
}

/// Where a session's answers go: its socket, or memory (an in-process connection, [`super::InProcess`]).
pub(super) enum Outlet {
    Tcp(TcpStream),
    Memory(Vec<u8>),
}

impl Outlet {
    fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self {
            Outlet::Tcp(s) => s.write_all(bytes),
            Outlet::Memory(v) => {
                v.extend_from_slice(bytes);
                Ok(())
            }
        }
    }

    pub(super) fn shutdown(&mut self) {
        if let Outlet::Tcp(s) = self {
            let _ = s.shutdown(Shutdown::Both);
        }
    }
}

impl Session {
    pub(super) fn new(shared: &Shared, writer: Outlet) -> Arc<Session> {
        let id = shared.next_session.fetch_add(1, Ordering::SeqCst);
        Arc::new(Session { id, writer: Mutex::new(writer), state: Mutex::new(SessionState { next_recipe: 1, ..Default::default() }) })
    }
}

#[derive(Default)]
pub(super) struct SessionState {
    pub(super) negotiated: bool,
    pub(super) running: bool,
    pub(super) outputs: Option<(Recipe, u64)>,
    pub(super) inputs: HashMap<u8, Recipe>,
    pub(super) next_recipe: u8,
}

pub(super) fn accept_rtde(shared: &Arc<Shared>, listener: TcpListener) {
    let mut readers = Vec::new();
    while !shared.stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, _)) => {
                let _ = stream.set_nonblocking(false);
                let _ = stream.set_nodelay(true);
                let Ok(writer) = stream.try_clone() else { continue };
                let _ = writer.set_write_timeout(Some(Duration::from_millis(500)));
                let session = Session::new(shared, Outlet::Tcp(writer));
                lock(&shared.sessions).push(session.clone());
                let s = shared.clone();
                readers.push(thread::spawn(move || serve_session(&s, &session, stream)));
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => thread::sleep(Duration::from_millis(5)),
            Err(_) => thread::sleep(Duration::from_millis(5)),
        }
    }
    for r in readers {
        let _ = r.join();
    }
}

pub(super) fn send_or_drop(shared: &Shared, session: &Arc<Session>, bytes: &[u8]) {
    let failed = lock(&session.writer).write_all(bytes).is_err();
    if failed {
        close_session(shared, session);
    }
}

pub(super) fn close_session(shared: &Shared, session: &Arc<Session>) {
    lock(&session.writer).shutdown();
    lock(&shared.sessions).retain(|s| s.id != session.id);
    lock(&shared.sim).owners.retain(|_, owner| *owner != session.id);
}

pub(super) fn reply(shared: &Shared, session: &Arc<Session>, m: &ServerMessage) {
    if let Ok(bytes) = m.encode() {
        send_or_drop(shared, session, &bytes);
    }
}

pub(super) fn text(shared: &Shared, session: &Arc<Session>, level: Level, message: &str) {
    reply(shared, session, &ServerMessage::Text(TextMessage::new(level, "istar virtual UR3", message)));
}

pub(super) fn refuse(shared: &Shared, session: &Arc<Session>, message: &str) {
    lock(&shared.sim).refused_packets += 1;
    text(shared, session, Level::Error, message);
}

pub(super) fn serve_session(shared: &Shared, session: &Arc<Session>, mut stream: TcpStream) {
    let mut framer = Framer::new();
    let mut buf = [0u8; 4096];
    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
    let mut last_state = None;
    while !shared.stop.load(Ordering::SeqCst) {
        let n = match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => 0,
            Err(_) => break,
        };
        if take_bytes(shared, session, &mut framer, &buf[..n], &mut last_state).is_err() {
            return;
        }
    }
    close_session(shared, session);
}

/// What a connection does with bytes that arrived: frames them into packets and handles each,
/// then tells the client if the program stopped since `last_state`. `Err` when the stream can
/// no longer be framed: the session is then closed.
pub(super) fn take_bytes(
    shared: &Shared,
    session: &Arc<Session>,
    framer: &mut Framer,
    bytes: &[u8],
    last_state: &mut Option<ProgramState>,
) -> Result<(), ()> {
    framer.push(bytes);
    loop {
        match framer.next_packet() {
            Ok(Some((k, payload))) => match ClientMessage::decode_payload(k, &payload) {
                Ok(m) => handle(shared, session, m),
                Err(e) => refuse(shared, session, &format!("refused packet '{}': {e}", printable(k))),
            },
            Ok(None) => break,
            Err(e) => {
                refuse(shared, session, &format!("{e}; closing the connection"));
                close_session(shared, session);
                return Err(());
            }
        }
    }
    // Tell this client when the program stops.
    let (state, reason) = {
        let sim = lock(&shared.sim);
        (sim.program.state, sim.program.reason.clone())
    };
    if *last_state != Some(state) {
        if state.stopped() && last_state.is_some() {
            text(shared, session, Level::Error, reason.as_deref().unwrap_or("program stopped"));
        }
        *last_state = Some(state);
    }
    Ok(())
}

pub(super) fn printable(k: u8) -> String {
    if k.is_ascii_graphic() {
        format!("{}", k as char)
    } else {
        format!("0x{k:02x}")
    }
}

pub(super) fn handle(shared: &Shared, session: &Arc<Session>, m: ClientMessage) {
    let mut st = lock(&session.state);
    if !st.negotiated && !matches!(m, ClientMessage::RequestProtocolVersion(_) | ClientMessage::Text(_)) {
        drop(st);
        refuse(shared, session, "request protocol version 2 first");
        return;
    }
    match m {
        ClientMessage::RequestProtocolVersion(v) => {
            let accepted = v == PROTOCOL_VERSION && !st.running;
            st.negotiated |= accepted;
            drop(st);
            reply(shared, session, &ServerMessage::ProtocolVersion { accepted });
        }
        ClientMessage::GetControllerVersion => {
            drop(st);
            let (major, minor, bugfix, build) = controller_version(shared.cfg.control_hz);
            reply(shared, session, &ServerMessage::ControllerVersion { major, minor, bugfix, build });
        }
        ClientMessage::SetupOutputs { frequency, variables } => {
            let hz = shared.cfg.control_hz;
            let problem = if st.running {
                Some("pause before setting up outputs".to_string())
            } else if frequency > hz || frequency < 1.0 {
                Some(format!("output frequency {frequency} Hz is not within 1..{hz} Hz"))
            } else {
                None
            };
            let entries: Vec<RecipeEntry> =
                variables.iter().map(|n| output_type(n).map(RecipeEntry::Field).unwrap_or(RecipeEntry::NotFound)).collect();
            let types: Vec<FieldType> = entries
                .iter()
                .filter_map(|e| match e {
                    RecipeEntry::Field(t) => Some(*t),
                    _ => None,
                })
                .collect();
            let id = if problem.is_none() && types.len() == variables.len() {
                let id = st.next_recipe;
                st.next_recipe = st.next_recipe.wrapping_add(1).max(1);
                let every = (hz / frequency).round().max(1.0) as u64;
                st.outputs = Some((Recipe { id, names: variables.clone(), types }, every));
                id
            } else {
                0
            };
            drop(st);
            if let Some(p) = problem {
                refuse(shared, session, &p);
                reply(shared, session, &ServerMessage::OutputSetup { recipe_id: 0, entries: Vec::new() });
            } else {
                reply(shared, session, &ServerMessage::OutputSetup { recipe_id: id, entries });
            }
        }
        ClientMessage::SetupInputs { variables } => {
            if st.running {
                drop(st);
                refuse(shared, session, "pause before setting up inputs");
                reply(shared, session, &ServerMessage::InputSetup { recipe_id: 0, entries: Vec::new() });
                return;
            }
            drop(st);
            let owners = lock(&shared.sim).owners.clone();
            let entries: Vec<RecipeEntry> = variables
                .iter()
                .map(|n| match input_type(n) {
                    None => RecipeEntry::NotFound,
                    Some(_) if owners.get(n).is_some_and(|o| *o != session.id) => RecipeEntry::InUse,
                    Some(t) => RecipeEntry::Field(t),
                })
                .collect();
            let ok = entries.iter().all(|e| matches!(e, RecipeEntry::Field(_)));
            let id = if ok {
                let mut st = lock(&session.state);
                let id = st.next_recipe;
                st.next_recipe = st.next_recipe.wrapping_add(1).max(1);
                let types = entries
                    .iter()
                    .filter_map(|e| match e {
                        RecipeEntry::Field(t) => Some(*t),
                        _ => None,
                    })
                    .collect();
                st.inputs.insert(id, Recipe { id, names: variables.clone(), types });
                drop(st);
                let mut sim = lock(&shared.sim);
                for n in &variables {
                    sim.owners.insert(n.clone(), session.id);
                }
                id
            } else {
                0
            };
            reply(shared, session, &ServerMessage::InputSetup { recipe_id: id, entries });
        }
        ClientMessage::Start => {
            let ok = st.outputs.is_some() || !st.inputs.is_empty();
            drop(st);
            if !ok {
                refuse(shared, session, "set up an output or input recipe before start");
            }
            // The reply goes out before the first data package.
            reply(shared, session, &ServerMessage::Start { accepted: ok });
            lock(&session.state).running |= ok;
        }
        ClientMessage::Pause => {
            st.running = false;
            drop(st);
            reply(shared, session, &ServerMessage::Pause { accepted: true });
        }
        ClientMessage::Data(d) => {
            // Inputs apply from the moment their recipe is set up, started or not, as on UR's
            // controllers: ur_rtde's RTDEIOInterface writes registers without ever sending start.
            let recipe = st.inputs.get(&d.recipe_id).cloned();
            drop(st);
            let Some(recipe) = recipe else {
                refuse(shared, session, &DecodeError::UnknownRecipe(d.recipe_id).to_string());
                return;
            };
            match recipe.unpack(&d) {
                Ok(values) => {
                    let mut sim = lock(&shared.sim);
                    for (n, v) in recipe.names.iter().zip(values) {
                        if let Some(i) = register_index(n, "input_int_register_") {
                            sim.regs.ints[i] = v.as_i64().unwrap_or(0) as i32;
                        } else if let Some(i) = register_index(n, "input_double_register_") {
                            sim.regs.doubles[i] = v.as_f64().unwrap_or(f64::NAN);
                        }
                    }
                    sim.input_seq += 1;
                    drop(sim);
                    shared.input_arrived.notify_all();
                }
                Err(e) => refuse(shared, session, &format!("refused data package: {e}")),
            }
        }
        ClientMessage::Text(_) => {}
    }
}

// ---------------------------------------------------------------------------------------
// The camera.
