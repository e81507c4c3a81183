//! `istar ur3`: one command serves a virtual UR3, another drives it over RTDE, as a user
//! would run them in two terminals; the benchmark prints one JSON document.
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

fn istar() -> Command {
    Command::new(env!("CARGO_BIN_EXE_istar"))
}

/// A free port pair on loopback for this test process.
fn ports() -> (u16, u16) {
    let a = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let b = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    (a.local_addr().unwrap().port(), b.local_addr().unwrap().port())
}

#[test]
fn serve_then_run_drives_the_virtual_ur3_over_rtde() {
    let (rtde, camera) = ports();
    let (rtde_s, camera_s) = (rtde.to_string(), camera.to_string());
    let mut server = istar()
        .args(["ur3", "serve", "--variant", "place-lid-open", "--seed", "2", "--port", &rtde_s, "--camera-port", &camera_s])
        .args(["--lockstep", "--watchdog-ms", "200", "--duration", "120", "--json"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(server.stdout.as_mut().unwrap()).read_line(&mut first).unwrap();
    let started: serde_json::Value = serde_json::from_str(&first).expect("serve prints its addresses as JSON");
    assert_eq!(started["rtde"], format!("127.0.0.1:{rtde}"));
    let out = istar()
        .args(["ur3", "run", "--host", "127.0.0.1", "--port", &rtde_s, "--camera-port", &camera_s, "--policy", "expert-replay", "--json"])
        .output()
        .unwrap();
    let _ = server.kill();
    let _ = server.wait();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    assert_eq!(v["stop"], serde_json::Value::Null);
    assert_eq!(v["task_success"], true);
    assert!(v["chunks"].as_u64().unwrap() >= 3);
}

#[test]
fn run_without_a_robot_fails_with_a_message() {
    let (rtde, camera) = ports();
    let out = istar()
        .args([
            "ur3",
            "run",
            "--port",
            &rtde.to_string(),
            "--camera-port",
            &camera.to_string(),
            "--policy",
            "expert-replay",
            "--timeout",
            "0.5",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("camera") || err.contains("connect"), "{err}");
    let out = istar().args(["ur3", "serve", "--hz", "250", "--port", &rtde.to_string()]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("125 (CB3) or 500"));
}
