//! Helpers of the UR3 tests: a bare istar servo client and a raw RTDE stream.
use istar_core::rtde::client::RtdeClient;
use istar_core::rtde::codec::{Framer, ServerMessage, Value};
use istar_core::rtde::registers;
use istar_core::rtde::virtual_ur3::{VirtualConfig, VirtualUr3};
use istar_core::sim::tasks::TaskSpec;
use std::io::{Read, Write};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpStream};
use std::time::{Duration, Instant};

/// A client that writes the istar servo registers directly, one cycle at a time.
pub struct RawServo {
    pub client: RtdeClient,
    pub q0: [f64; 6],
    watchdog: i32,
}

impl RawServo {
    pub fn connect(addr: SocketAddr) -> Self {
        let mut client = RtdeClient::connect(addr, Duration::from_secs(2)).unwrap();
        let out = client.setup_outputs(125.0, &registers::output_variables()).unwrap();
        client.setup_inputs(&registers::input_variables()).unwrap();
        client.start().unwrap();
        let v = client.receive_outputs(Duration::from_secs(2)).unwrap();
        let q0 = v[out.index("actual_q").unwrap()].as_vector6d().unwrap();
        Self { client, q0, watchdog: 0 }
    }

    /// Waits for the next state, then writes the targets, the command and a new watchdog value.
    pub fn cycle(&mut self, q: [f64; 6], cmd: i32) {
        let _ = self.client.receive_outputs(Duration::from_secs(2)).unwrap();
        self.watchdog += 1;
        let mut v: Vec<Value> = q.iter().map(|x| Value::Double(*x)).collect();
        v.extend([Value::Double(0.0), Value::Int32(self.watchdog), Value::Int32(cmd)]);
        self.client.send_inputs(&v).unwrap();
    }

    /// The socket closes at once, as when the client's process is killed.
    pub fn kill(self) {
        self.client.close();
    }
}

/// A bare TCP stream to an RTDE server.
pub struct RawStream {
    stream: TcpStream,
    framer: Framer,
}

impl RawStream {
    pub fn connect(addr: SocketAddr) -> Self {
        let stream = TcpStream::connect(addr).unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        Self { stream, framer: Framer::new() }
    }

    pub fn send(&mut self, bytes: &[u8]) {
        self.stream.write_all(bytes).unwrap();
    }

    pub fn receive(&mut self) -> ServerMessage {
        loop {
            if let Some((k, p)) = self.framer.next_packet().unwrap() {
                return ServerMessage::decode_payload(k, &p).unwrap();
            }
            let mut buf = [0u8; 4096];
            let n = self.stream.read(&mut buf).unwrap();
            assert!(n > 0, "server closed the connection");
            self.framer.push(&buf[..n]);
        }
    }

    /// The next text message, skipping data packages.
    pub fn until_text(&mut self) -> String {
        loop {
            if let ServerMessage::Text(t) = self.receive() {
                return t.message;
            }
        }
    }

    /// Whether the server closes the connection within `d`.
    pub fn closed_within(&mut self, d: Duration) -> bool {
        let end = Instant::now() + d;
        let mut buf = [0u8; 4096];
        while Instant::now() < end {
            match self.stream.read(&mut buf) {
                Ok(0) => return true,
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => return true,
                Err(_) => {}
            }
        }
        false
    }
}

/// A virtual UR3 whose RTDE port is 30004 (what standard clients dial), on a loopback
/// address of its own (127.0.0.x) so that it meets no other server.
pub fn robot_on_port_30004(spec: TaskSpec) -> (VirtualUr3, IpAddr) {
    let base = (std::process::id() % 200) as u8;
    for k in 0..50u8 {
        let ip = IpAddr::V4(Ipv4Addr::new(127, 0, 0, 2 + base.wrapping_add(k) % 250));
        let cfg = VirtualConfig { rtde_addr: SocketAddr::new(ip, 30004), ..VirtualConfig::ephemeral(spec.clone()) };
        if let Ok(r) = VirtualUr3::start(cfg) {
            return (r, ip);
        }
    }
    panic!("no loopback address with a free port 30004");
}

/// A Python that has UR's standard RTDE client library `ur_rtde` (scripts/setup.sh installs it).
pub fn python_with_ur_rtde() -> String {
    let mut candidates: Vec<String> = Vec::new();
    if let Ok(p) = std::env::var("ISTAR_PYTHON") {
        candidates.push(p);
    }
    if let Ok(v) = std::env::var("ISTAR_VENV") {
        candidates.push(format!("{v}/bin/python"));
    }
    if let Ok(h) = std::env::var("HOME") {
        candidates.push(format!("{h}/.cache/istar-venv/bin/python"));
    }
    candidates.push("python3".into());
    for c in &candidates {
        let ok = std::process::Command::new(c).args(["-c", "import rtde_receive, rtde_io"]).output();
        if ok.map(|o| o.status.success()).unwrap_or(false) {
            return c.clone();
        }
    }
    panic!("no Python with ur_rtde among {candidates:?}: run `bash scripts/setup.sh` (it installs ur-rtde from PyPI)");
}
