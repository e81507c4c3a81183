//! `istar demo`: builds the browser demo (web/ → www/pkg/) and serves `www/` over http on
//! 127.0.0.1 (a small static file server; `--addr` to bind elsewhere).
use clap::Args;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Component, Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The most a request's line and headers may take together, and how many header lines.
const MAX_HEAD: u64 = 16 * 1024;
const MAX_HEADER_LINES: usize = 100;
/// How long a client may take to send its request; a silent one is dropped after it.
const READ_TIMEOUT: Duration = Duration::from_secs(10);
/// Connections served at once; more are answered 503 and closed.
const MAX_CONNECTIONS: usize = 64;

#[derive(Args)]
pub struct DemoArgs {
    /// Address to serve on.
    #[arg(long, default_value = "127.0.0.1:8000")]
    addr: String,
    /// Serve what www/pkg holds without building it first.
    #[arg(long)]
    no_build: bool,
    /// Build the optimised wasm (release, wasm-opt, gzip and brotli copies; about 30 minutes on 2 quiet cores from
    /// clean) instead of the development build (minutes).
    #[arg(long)]
    release: bool,
    /// The folder to serve (default: the repository's www/).
    #[arg(long)]
    root: Option<PathBuf>,
}

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

pub fn demo(a: DemoArgs) -> Result<(), String> {
    let root = a.root.clone().unwrap_or_else(|| repo_root().join("www"));
    if !a.no_build {
        let mut cmd = Command::new("bash");
        cmd.arg(repo_root().join("scripts/build-web.sh"));
        if a.release {
            cmd.env("ISTAR_WEB_PROFILE", "release").env("ISTAR_WASM_OPT", "1");
        }
        let status = cmd.status().map_err(|e| format!("cannot run scripts/build-web.sh: {e}"))?;
        if !status.success() {
            return Err("building the wasm failed (see above); run `bash scripts/setup.sh` if a tool is missing".into());
        }
    }
    if !root.join("pkg/istar_web_bg.wasm").exists() {
        return Err(format!("{} has no pkg/istar_web_bg.wasm: build it (drop --no-build)", root.display()));
    }
    let listener = TcpListener::bind(&a.addr).map_err(|e| format!("cannot listen on {}: {e}", a.addr))?;
    let local = listener.local_addr().map_err(|e| e.to_string())?;
    println!("istar demo: serving {} at http://{local}/", root.display());
    println!("  the demo page:        http://{local}/index.html");
    println!("  two embedded widgets: http://{local}/embed.html");
    std::io::stdout().flush().ok();
    let open = Arc::new(AtomicUsize::new(0));
    for stream in listener.incoming() {
        let Ok(mut stream) = stream else { continue };
        if open.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
            open.fetch_sub(1, Ordering::SeqCst);
            let _ = stream.set_write_timeout(Some(Duration::from_secs(1)));
            let _ = respond(&mut stream, "503 Service Unavailable", "text/plain", &[], b"too many connections\n", false);
            continue;
        }
        let (root, open) = (root.clone(), open.clone());
        std::thread::spawn(move || {
            let _ = serve(stream, &root, READ_TIMEOUT);
            open.fetch_sub(1, Ordering::SeqCst);
        });
    }
    Ok(())
}

fn content_type(p: &Path) -> &'static str {
    match p.extension().and_then(|e| e.to_str()).unwrap_or("") {
        "html" => "text/html; charset=utf-8",
        "js" | "mjs" => "text/javascript; charset=utf-8",
        "css" => "text/css; charset=utf-8",
        "wasm" => "application/wasm",
        "json" => "application/json",
        "png" => "image/png",
        "svg" => "image/svg+xml",
        "ts" => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}

/// The file for a request path inside `root`, refusing anything that climbs out of it.
pub fn resolve(root: &Path, url_path: &str) -> Option<PathBuf> {
    let path = url_path.split(['?', '#']).next().unwrap_or("/");
    let rel = Path::new(path.trim_start_matches('/'));
    if rel.components().any(|c| !matches!(c, Component::Normal(_))) {
        return None;
    }
    let mut p = root.join(rel);
    if p.is_dir() {
        p = p.join("index.html");
    }
    // A symbolic link inside `root` that leads out of it is refused too.
    let inside = match (p.canonicalize(), root.canonicalize()) {
        (Ok(file), Ok(root)) => file.starts_with(root),
        _ => false,
    };
    (inside && p.is_file()).then_some(p)
}

/// Answers one request. The request's line and headers are bounded ([`MAX_HEAD`],
/// [`MAX_HEADER_LINES`]: 431 beyond them), and a client that sends nothing for `read_timeout`
/// is dropped.
fn serve(mut stream: TcpStream, root: &Path, read_timeout: Duration) -> std::io::Result<()> {
    stream.set_read_timeout(Some(read_timeout))?;
    stream.set_write_timeout(Some(Duration::from_secs(30)))?;
    let mut reader = BufReader::new(stream.try_clone()?).take(MAX_HEAD);
    let mut line = String::new();
    if reader.read_line(&mut line)? == 0 {
        return Ok(());
    }
    // The answer, then the rest of what the client sends is read and dropped (a bounded
    // amount): closing with unread input would reset the connection before the answer arrives.
    let too_large = |s: &mut TcpStream| {
        respond(s, "431 Request Header Fields Too Large", "text/plain", &[], b"request head too large\n", false)?;
        s.shutdown(std::net::Shutdown::Write)?;
        std::io::copy(&mut Read::by_ref(s).take(1 << 20), &mut std::io::sink()).map(|_| ())
    };
    let mut accept_encoding = String::new();
    let mut lines = 0;
    loop {
        let mut h = String::new();
        let n = reader.read_line(&mut h)?;
        if reader.limit() == 0 {
            return too_large(&mut stream);
        }
        if n == 0 || h == "\r\n" || h == "\n" {
            break;
        }
        lines += 1;
        if lines > MAX_HEADER_LINES {
            return too_large(&mut stream);
        }
        let lower = h.to_ascii_lowercase();
        if let Some(v) = lower.strip_prefix("accept-encoding:") {
            accept_encoding = v.trim().to_string();
        }
    }
    let mut parts = line.split_whitespace();
    let (method, target) = (parts.next().unwrap_or(""), parts.next().unwrap_or("/"));
    if method != "GET" && method != "HEAD" {
        return respond(&mut stream, "405 Method Not Allowed", "text/plain", &[], b"only GET and HEAD\n", method == "HEAD");
    }
    let target = percent_decode(target);
    let Some(file) = resolve(root, &target) else {
        return respond(&mut stream, "404 Not Found", "text/plain", &[], format!("not found: {target}\n").as_bytes(), method == "HEAD");
    };
    let ctype = content_type(&file);
    let (body_path, extra): (PathBuf, Vec<(&str, &str)>) = match precompressed(&file, &accept_encoding) {
        Some((path, encoding)) => (path, vec![("Content-Encoding", encoding), ("Vary", "Accept-Encoding")]),
        None => (file, vec![]),
    };
    let mut body = Vec::new();
    std::fs::File::open(&body_path)?.read_to_end(&mut body)?;
    respond(&mut stream, "200 OK", ctype, &extra, &body, method == "HEAD")
}

/// The smallest precompressed copy of `file` that the client accepts: `file.br` (brotli, which
/// `scripts/build-web.sh` writes for the release wasm) before `file.gz`, by the request's
/// Accept-Encoding tokens (a token with `q=0` is refused).
pub fn precompressed(file: &Path, accept_encoding: &str) -> Option<(PathBuf, &'static str)> {
    let accepts = |coding: &str| {
        accept_encoding.split(',').any(|t| {
            let mut parts = t.split(';').map(str::trim);
            parts.next() == Some(coding)
                && parts.all(|p| p.strip_prefix("q=").and_then(|q| q.trim().parse::<f32>().ok()).is_none_or(|q| q > 0.0))
        })
    };
    [("br", "br"), ("gz", "gzip")].into_iter().find_map(|(ext, coding)| {
        let p = PathBuf::from(format!("{}.{ext}", file.display()));
        (accepts(coding) && p.is_file()).then_some((p, coding))
    })
}

fn respond(s: &mut TcpStream, status: &str, ctype: &str, extra: &[(&str, &str)], body: &[u8], head: bool) -> std::io::Result<()> {
    let mut h = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nCache-Control: no-cache\r\nConnection: close\r\n",
        body.len()
    );
    for (k, v) in extra {
        h.push_str(&format!("{k}: {v}\r\n"));
    }
    h.push_str("\r\n");
    s.write_all(h.as_bytes())?;
    if !head {
        s.write_all(body)?;
    }
    s.flush()
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        // Two hex digits read as bytes: slicing the `&str` there would split a multi-byte
        // character after a lone '%' ("%a\u{e9}") and panic.
        let hex = |c: u8| (c as char).to_digit(16);
        if b[i] == b'%' && i + 2 < b.len() {
            if let (Some(hi), Some(lo)) = (hex(b[i + 1]), hex(b[i + 2])) {
                out.push((hi * 16 + lo) as u8);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(test)]
mod tests {
    use super::{percent_decode, precompressed, serve};
    use std::io::{Read, Write};
    use std::net::{TcpListener, TcpStream};
    use std::time::{Duration, Instant};

    /// What the server answers to `request` (the client then closes its side).
    fn exchange(request: &[u8], read_timeout: Duration) -> String {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let server = std::thread::spawn(move || {
            let (s, _) = listener.accept().unwrap();
            let _ = serve(s, &std::env::temp_dir(), read_timeout);
        });
        let mut c = TcpStream::connect(addr).unwrap();
        c.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        let _ = c.write_all(request);
        let mut out = Vec::new();
        let _ = c.read_to_end(&mut out);
        drop(c);
        server.join().unwrap();
        String::from_utf8_lossy(&out).into_owned()
    }

    #[cfg(unix)]
    #[test]
    fn paths_that_leave_the_served_folder_are_refused_symbolic_links_included() {
        use super::resolve;
        let base = std::env::temp_dir().join(format!("istar-demo-resolve-{}", std::process::id()));
        let (root, outside) = (base.join("www"), base.join("secret.txt"));
        std::fs::create_dir_all(root.join("sub")).unwrap();
        std::fs::write(root.join("index.html"), "page").unwrap();
        std::fs::write(root.join("sub/a.js"), "js").unwrap();
        std::fs::write(&outside, "secret").unwrap();
        std::os::unix::fs::symlink(&outside, root.join("link.txt")).unwrap();
        std::os::unix::fs::symlink(&base, root.join("up")).unwrap();
        std::os::unix::fs::symlink(root.join("sub/a.js"), root.join("inner.js")).unwrap();
        assert_eq!(resolve(&root, "/"), Some(root.join("index.html")));
        assert_eq!(resolve(&root, "/sub/a.js?v=1"), Some(root.join("sub/a.js")));
        assert_eq!(resolve(&root, "/inner.js"), Some(root.join("inner.js")), "a link that stays inside is served");
        for bad in ["/../secret.txt", "/sub/../../secret.txt", "//etc/passwd", "/link.txt", "/up/secret.txt", "/missing.js"] {
            assert_eq!(resolve(&root, bad), None, "{bad}");
        }
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn oversized_request_heads_are_refused_and_silent_clients_dropped() {
        let long = format!("GET / HTTP/1.1\r\nX-Long: {}\r\n\r\n", "a".repeat(20_000));
        assert!(exchange(long.as_bytes(), Duration::from_secs(5)).starts_with("HTTP/1.1 431"));
        let many: String =
            std::iter::once("GET / HTTP/1.1\r\n".to_string()).chain((0..200).map(|i| format!("X-{i}: 1\r\n"))).collect::<String>() + "\r\n";
        assert!(exchange(many.as_bytes(), Duration::from_secs(5)).starts_with("HTTP/1.1 431"));
        let hundred: String = std::iter::once("GET /no-such-file HTTP/1.1\r\n".to_string())
            .chain((0..100).map(|i| format!("X-{i}: 1\r\n")))
            .collect::<String>()
            + "\r\n";
        assert!(exchange(hundred.as_bytes(), Duration::from_secs(5)).starts_with("HTTP/1.1 404"), "100 header lines are allowed");
        // A request that never ends is dropped after the read timeout, without an answer.
        let t = Instant::now();
        assert_eq!(exchange(b"GET / HTTP/1.1\r\nHost: x\r\n", Duration::from_millis(300)), "");
        assert!(t.elapsed() < Duration::from_secs(10));
        // A plain request still gets its answer.
        assert!(exchange(b"GET /no-such-file HTTP/1.1\r\n\r\n", Duration::from_secs(5)).starts_with("HTTP/1.1 404"));
    }

    #[test]
    fn percent_decoding_reads_escapes_and_leaves_the_rest_without_panicking() {
        assert_eq!(percent_decode("a%20b%2Fc"), "a b/c");
        assert_eq!(percent_decode("%zz%4"), "%zz%4");
        // A lone '%' before a multi-byte character (this panicked the connection's thread).
        assert_eq!(percent_decode("%a\u{e9}"), "%a\u{e9}");
        assert_eq!(percent_decode("%\u{e9}x"), "%\u{e9}x");
        assert_eq!(percent_decode("%C3%A9"), "\u{e9}");
    }

    #[test]
    fn the_smallest_accepted_precompressed_copy_is_served() {
        let dir = std::env::temp_dir().join(format!("istar-demo-enc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let wasm = dir.join("m.wasm");
        std::fs::write(&wasm, b"raw").unwrap();
        assert_eq!(precompressed(&wasm, "gzip, deflate, br, zstd"), None, "no copies written yet");
        std::fs::write(dir.join("m.wasm.gz"), b"gz").unwrap();
        assert_eq!(precompressed(&wasm, "gzip, deflate, br, zstd").map(|p| p.1), Some("gzip"));
        std::fs::write(dir.join("m.wasm.br"), b"br").unwrap();
        assert_eq!(precompressed(&wasm, "gzip, deflate, br, zstd").map(|p| p.1), Some("br"));
        assert_eq!(precompressed(&wasm, "gzip;q=1.0, br;q=0").map(|p| p.1), Some("gzip"));
        assert_eq!(precompressed(&wasm, "identity"), None);
        assert_eq!(precompressed(&wasm, ""), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
