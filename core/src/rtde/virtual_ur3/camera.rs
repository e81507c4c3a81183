//! The camera port: one JSON line per request (`observation`, `task`, `status`).
use super::*;

pub(super) fn accept_camera(shared: &Arc<Shared>, listener: TcpListener) {
    let mut readers = Vec::new();
    while !shared.stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, _)) => {
                let _ = stream.set_nonblocking(false);
                let s = shared.clone();
                readers.push(thread::spawn(move || serve_camera(&s, stream)));
            }
            Err(_) => thread::sleep(Duration::from_millis(5)),
        }
    }
    for r in readers {
        let _ = r.join();
    }
}

pub(super) fn serve_camera(shared: &Shared, stream: TcpStream) {
    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
    // Each answer goes out at once: with Nagle's algorithm a reply waited for the client's
    // delayed acknowledgement, 44 ms per request on loopback (`docs/results/reliability.md`).
    let _ = stream.set_nodelay(true);
    let Ok(mut writer) = stream.try_clone() else { return };
    let mut reader = BufReader::new(stream.take(1 << 20));
    let mut line = String::new();
    while !shared.stop.load(Ordering::SeqCst) {
        match reader.read_line(&mut line) {
            Ok(0) => return,
            Ok(_) if !line.ends_with('\n') => continue,
            Ok(_) => {}
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => continue,
            Err(_) => return,
        }
        if line.len() > 256 {
            let _ = writer.write_all(b"{\"error\":\"request line longer than 256 bytes\"}\n");
            return;
        }
        let mut answer = answer(shared, &line);
        answer.push('\n');
        line.clear();
        if writer.write_all(answer.as_bytes()).is_err() {
            return;
        }
    }
}

/// The camera's answer to one request line (without its newline).
pub(super) fn answer(shared: &Shared, line: &str) -> String {
    let sim = lock(&shared.sim);
    match line.trim() {
        "observation" => serde_json::to_string(&Observation::of(&sim.world)).unwrap_or_default(),
        "task" => serde_json::json!({ "spec": sim.spec, "prompt": sim.prompt }).to_string(),
        "status" => serde_json::to_string(&status(&shared.cfg, &sim)).unwrap_or_default(),
        other => serde_json::json!({ "error": format!("unknown request '{}' (known: observation, task, status)", other.escape_default()) })
            .to_string(),
    }
}
