//! The demo server in-process on 127.0.0.1:0 against a temporary root, spoken to with raw
//! `TcpStream` requests: what it refuses (paths leaving the root, oversized heads, slow
//! clients, methods other than GET and HEAD, connections beyond the limit) and what it serves.
use istar_serve::{Limits, Server};
use std::collections::HashMap;
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const SECRET: &str = "SECRET outside the root";
const WASM: &[u8] = b"\0asm\x01\0\0\0 the raw module";
const WASM_BR: &[u8] = b"brotli bytes";
const WASM_GZ: &[u8] = b"gzip bytes";

/// `base/secret.txt` outside the root `base/www/`, which holds pages, a module with both
/// compressed copies, and symbolic links leading out of it and staying inside.
struct Site {
    _dir: tempfile::TempDir,
    root: PathBuf,
}

fn site() -> Site {
    let dir = tempfile::tempdir().unwrap();
    let base = dir.path().to_path_buf();
    let root = base.join("www");
    std::fs::create_dir_all(root.join("sub")).unwrap();
    std::fs::create_dir_all(root.join("pkg")).unwrap();
    std::fs::write(base.join("secret.txt"), SECRET).unwrap();
    std::fs::write(root.join("index.html"), "<!doctype html><title>page</title>").unwrap();
    std::fs::write(root.join("sub/index.html"), "sub page").unwrap();
    std::fs::write(root.join("sub/a.js"), "export const a = 1;").unwrap();
    std::fs::write(root.join("pkg/m.wasm"), WASM).unwrap();
    std::fs::write(root.join("pkg/m.wasm.br"), WASM_BR).unwrap();
    std::fs::write(root.join("pkg/m.wasm.gz"), WASM_GZ).unwrap();
    std::fs::write(root.join("digits.txt"), "0123456789".repeat(10)).unwrap();
    std::fs::write(root.join("leak.js"), "inside").unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::symlink;
        symlink(base.join("secret.txt"), root.join("link-out.txt")).unwrap();
        symlink(&base, root.join("up")).unwrap();
        symlink(root.join("sub/a.js"), root.join("inner.js")).unwrap();
        symlink("sub", root.join("linkdir")).unwrap();
        // A compressed copy that leads out: ServeDir would send it to a browser accepting br.
        symlink(base.join("secret.txt"), root.join("leak.js.br")).unwrap();
    }
    Site { _dir: dir, root }
}

/// Starts a server on 127.0.0.1:0 in a thread of its own (its own tokio runtime).
fn start(root: &Path, limits: Limits) -> SocketAddr {
    let (tx, rx) = std::sync::mpsc::channel();
    let root = root.to_path_buf();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(async move {
            let server = Server::bind("127.0.0.1:0", &root, limits).await.unwrap();
            tx.send(server.local_addr().unwrap()).unwrap();
            server.run().await.unwrap();
        });
    });
    rx.recv_timeout(Duration::from_secs(10)).unwrap()
}

fn limits() -> Limits {
    Limits { header_timeout: Duration::from_secs(5), ..Limits::default() }
}

#[derive(Debug)]
struct Answer {
    status: u16,
    headers: HashMap<String, String>,
    body: Vec<u8>,
}

impl Answer {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers.get(name).map(String::as_str)
    }
}

/// Everything the server sends on a connection, until it closes it (a reset after data
/// ends it too).
fn read_all(c: &mut TcpStream) -> Vec<u8> {
    let mut out = Vec::new();
    let mut buf = [0u8; 8192];
    loop {
        match c.read(&mut buf) {
            Ok(0) => return out,
            Ok(n) => out.extend_from_slice(&buf[..n]),
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => panic!("no answer within the read timeout"),
            Err(_) => return out,
        }
    }
}

fn parse(raw: &[u8]) -> Answer {
    let end = raw.windows(4).position(|w| w == b"\r\n\r\n").unwrap_or_else(|| panic!("no head in {:?}", String::from_utf8_lossy(raw)));
    let head = String::from_utf8(raw[..end].to_vec()).unwrap();
    let mut lines = head.split("\r\n");
    let status = lines.next().unwrap().split(' ').nth(1).unwrap().parse().unwrap();
    let headers = lines
        .map(|l| {
            let (k, v) = l.split_once(':').unwrap();
            (k.trim().to_ascii_lowercase(), v.trim().to_string())
        })
        .collect();
    Answer { status, headers, body: raw[end + 4..].to_vec() }
}

/// Sends `raw` as it is and reads the answer to the end of the connection.
fn send(addr: SocketAddr, raw: &[u8]) -> Answer {
    let mut c = TcpStream::connect(addr).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    c.write_all(raw).unwrap();
    parse(&read_all(&mut c))
}

/// A request for `target` with extra header lines, closing the connection after the answer.
fn get(addr: SocketAddr, method: &str, target: &str, headers: &[&str]) -> Answer {
    let mut req = format!("{method} {target} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n");
    for h in headers {
        req.push_str(h);
        req.push_str("\r\n");
    }
    req.push_str("\r\n");
    send(addr, req.as_bytes())
}

#[test]
fn paths_leaving_the_root_are_refused_and_links_staying_inside_are_served() {
    let site = site();
    let addr = start(&site.root, limits());
    let mut attempts = vec![
        "/../secret.txt",
        "/sub/../../secret.txt",
        "/%2e%2e/secret.txt",
        "/%2E%2E%2Fsecret.txt",
        "/sub/%2e%2e/%2e%2e/secret.txt",
        "/..%2fsecret.txt",
        "/..%5csecret.txt",
        "/..\\secret.txt",
        "/%5c..%5csecret.txt",
        "//etc/passwd",
        "/%2fetc/passwd",
        "/%2F%2Fetc%2Fpasswd",
        "http://127.0.0.1/../secret.txt",
        "/index.html%00",
        "/%00/../secret.txt",
        "/%ff",
        "/%c0%ae%c0%ae/secret.txt",
        "/%a",
        "/%",
    ];
    if cfg!(unix) {
        attempts.extend(["/link-out.txt", "/up/secret.txt", "/up/", "/up"]);
    }
    for target in &attempts {
        let a = get(addr, "GET", target, &[]);
        assert_eq!(a.status, 404, "{target}: {a:?}");
        assert!(!String::from_utf8_lossy(&a.body).contains("SECRET"), "{target}");
    }
    // Bytes that are not even ASCII after a lone '%' (a multi-byte character): no panic.
    let a = send(addr, "GET /%a\u{e9} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".as_bytes());
    assert_eq!(a.status, 404, "{a:?}");
    if cfg!(unix) {
        // A compressed copy leading out is not sent, whatever the browser accepts.
        let a = get(addr, "GET", "/leak.js", &["Accept-Encoding: br"]);
        assert_eq!(a.status, 404);
        assert!(!String::from_utf8_lossy(&a.body).contains("SECRET"));
        // Links that stay inside are served.
        let a = get(addr, "GET", "/inner.js", &[]);
        assert_eq!((a.status, a.body.as_slice()), (200, &b"export const a = 1;"[..]));
        let a = get(addr, "GET", "/linkdir/a.js", &[]);
        assert_eq!((a.status, a.body.as_slice()), (200, &b"export const a = 1;"[..]));
    }
    // The server is still there after all of it.
    assert_eq!(get(addr, "GET", "/", &[]).status, 200);
}

#[test]
fn files_folders_and_missing_files() {
    let site = site();
    let addr = start(&site.root, limits());
    let a = get(addr, "GET", "/", &[]);
    assert_eq!((a.status, a.body.as_slice()), (200, &b"<!doctype html><title>page</title>"[..]));
    assert_eq!(a.header("content-type"), Some("text/html"));
    assert_eq!(a.header("cache-control"), Some("no-cache"));
    assert!(a.header("last-modified").is_some());
    assert_eq!(get(addr, "GET", "/sub/?v=1", &[]).body, b"sub page");
    let a = get(addr, "GET", "/sub", &[]);
    assert_eq!((a.status, a.header("location")), (307, Some("/sub/")));
    for missing in ["/missing.js", "/sub/missing/", "/index.html/x", "/pkg/"] {
        let a = get(addr, "GET", missing, &[]);
        assert_eq!(a.status, 404, "{missing}");
        assert_eq!(a.header("cache-control"), Some("no-cache"));
    }
}

#[test]
fn head_answers_the_headers_without_the_body() {
    let site = site();
    let addr = start(&site.root, limits());
    let a = get(addr, "HEAD", "/pkg/m.wasm", &[]);
    assert_eq!(a.status, 200);
    assert_eq!(a.header("content-length"), Some(WASM.len().to_string().as_str()));
    assert_eq!(a.header("content-type"), Some("application/wasm"));
    assert!(a.body.is_empty(), "{:?}", a.body);
    let a = get(addr, "HEAD", "/missing.js", &[]);
    assert_eq!(a.status, 404);
    assert!(a.body.is_empty());
}

#[test]
fn the_precompressed_copy_the_browser_accepts_is_sent() {
    let site = site();
    let addr = start(&site.root, limits());
    let cases: [(&[&str], Option<&str>, &[u8]); 5] = [
        (&["Accept-Encoding: gzip, deflate, br, zstd"], Some("br"), WASM_BR),
        (&["Accept-Encoding: br"], Some("br"), WASM_BR),
        (&["Accept-Encoding: gzip"], Some("gzip"), WASM_GZ),
        (&["Accept-Encoding: br;q=0, gzip"], Some("gzip"), WASM_GZ),
        (&[], None, WASM),
    ];
    for (headers, encoding, body) in cases {
        let a = get(addr, "GET", "/pkg/m.wasm", headers);
        assert_eq!(a.status, 200, "{headers:?}");
        assert_eq!(a.header("content-encoding"), encoding, "{headers:?}");
        assert_eq!(a.body, body, "{headers:?}");
        assert_eq!(a.header("content-type"), Some("application/wasm"));
        assert_eq!(a.header("vary").map(str::to_ascii_lowercase).as_deref(), Some("accept-encoding"));
    }
    // Without a copy the file itself is sent, whatever is accepted.
    let a = get(addr, "GET", "/index.html", &["Accept-Encoding: br, gzip"]);
    assert_eq!((a.status, a.header("content-encoding")), (200, None));
}

#[test]
fn ranges_and_conditional_requests() {
    let site = site();
    let addr = start(&site.root, limits());
    let a = get(addr, "GET", "/digits.txt", &["Range: bytes=10-19"]);
    assert_eq!(a.status, 206);
    assert_eq!(a.header("content-range"), Some("bytes 10-19/100"));
    assert_eq!(a.body, b"0123456789");
    assert_eq!(get(addr, "GET", "/digits.txt", &["Range: bytes=200-300"]).status, 416);
    let modified = get(addr, "GET", "/digits.txt", &[]).header("last-modified").unwrap().to_string();
    let a = get(addr, "GET", "/digits.txt", &[&format!("If-Modified-Since: {modified}")]);
    assert_eq!((a.status, a.body.len()), (304, 0));
}

#[test]
fn only_get_and_head_are_answered() {
    let site = site();
    let addr = start(&site.root, limits());
    for method in ["POST", "PUT", "DELETE", "OPTIONS", "PATCH"] {
        let a = get(addr, method, "/index.html", &["Content-Length: 5"]);
        assert_eq!(a.status, 405, "{method}");
        assert_eq!(a.header("allow"), Some("GET, HEAD"));
    }
    let a = send(addr, b"POST /index.html HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Length: 5\r\n\r\nhello");
    assert_eq!(a.status, 405);
    // A body that is announced and never sent holds nothing: the server answers and closes
    // (the test's limits give a head 5 s; this takes milliseconds).
    let t = Instant::now();
    let a = send(addr, b"POST /index.html HTTP/1.1\r\nHost: x\r\nContent-Length: 1000000\r\n\r\nabc");
    assert_eq!(a.status, 405);
    assert!(t.elapsed() < Duration::from_secs(2), "{:?}", t.elapsed());
}

#[test]
fn oversized_request_heads_are_refused_with_431() {
    let site = site();
    let addr = start(&site.root, limits());
    // A 20 KB header line, 200 header lines: refused, and the connection closed.
    let long = format!("GET / HTTP/1.1\r\nHost: x\r\nX-Long: {}\r\n\r\n", "a".repeat(20_000));
    let a = send(addr, long.as_bytes());
    assert_eq!(a.status, 431, "{a:?}");
    let many: String =
        std::iter::once("GET / HTTP/1.1\r\nHost: x\r\n".to_string()).chain((0..200).map(|i| format!("X-{i}: 1\r\n"))).collect();
    assert_eq!(send(addr, format!("{many}\r\n").as_bytes()).status, 431);
    // A head that is never finished but goes past the bound is refused as soon as it does.
    let mut c = TcpStream::connect(addr).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(3))).unwrap();
    c.write_all(format!("GET / HTTP/1.1\r\nX-Long: {}", "a".repeat(20_000)).as_bytes()).unwrap();
    assert_eq!(parse(&read_all(&mut c)).status, 431);
    // Up to the limits is fine: 100 header lines, a 15 KiB head.
    let hundred: String = std::iter::once("GET / HTTP/1.1\r\nHost: x\r\nConnection: close\r\n".to_string())
        .chain((0..98).map(|i| format!("X-{i}: 1\r\n")))
        .collect();
    assert_eq!(send(addr, format!("{hundred}\r\n").as_bytes()).status, 200);
    let big = format!("GET / HTTP/1.1\r\nHost: x\r\nConnection: close\r\nX-Long: {}\r\n\r\n", "a".repeat(15 * 1024));
    assert_eq!(send(addr, big.as_bytes()).status, 200);
}

#[test]
fn a_client_that_does_not_finish_its_head_is_dropped_after_the_timeout() {
    let site = site();
    let timeout = Duration::from_millis(500);
    let addr = start(&site.root, Limits { header_timeout: timeout, ..Limits::default() });
    // Half a head, then silence: the connection is closed without an answer.
    let mut c = TcpStream::connect(addr).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let t = Instant::now();
    c.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n").unwrap();
    assert_eq!(read_all(&mut c), b"");
    let took = t.elapsed();
    assert!(took >= timeout.mul_f32(0.8) && took < timeout + Duration::from_secs(3), "{took:?}");
    // A byte every 50 ms keeps no connection alive: the bound is on the whole head.
    let mut c = TcpStream::connect(addr).unwrap();
    let mut reader = c.try_clone().unwrap();
    reader.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let t = Instant::now();
    let drip = std::thread::spawn(move || {
        for b in b"GET / HTTP/1.1\r\nX-Slow: ".iter().chain([b'a'; 200].iter()) {
            if c.write_all(&[*b]).is_err() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    });
    assert_eq!(read_all(&mut reader), b"");
    assert!(t.elapsed() < timeout + Duration::from_secs(3), "{:?}", t.elapsed());
    drip.join().unwrap();
    // A connection kept alive after an answer is dropped after the same time.
    let mut c = TcpStream::connect(addr).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    c.write_all(b"GET /digits.txt HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let t = Instant::now();
    let raw = read_all(&mut c);
    assert_eq!(parse(&raw).status, 200);
    assert!(t.elapsed() < timeout + Duration::from_secs(3));
    // And a prompt client is answered.
    assert_eq!(get(addr, "GET", "/", &[]).status, 200);
}

#[test]
fn a_client_that_takes_no_data_is_dropped() {
    let site = site();
    let size = 32 << 20;
    std::fs::write(site.root.join("big.bin"), vec![7u8; size]).unwrap();
    let addr = start(&site.root, Limits { write_stall: Duration::from_millis(300), ..limits() });
    let mut c = TcpStream::connect(addr).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    c.write_all(b"GET /big.bin HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").unwrap();
    // Reads nothing while the server's send buffer and this receive buffer fill, then all
    // there is: the connection ended short of the file.
    std::thread::sleep(Duration::from_millis(1500));
    let got = read_all(&mut c).len();
    assert!(got < size, "the whole file ({got} bytes) came: the stalled write was not given up");
}

#[test]
fn connections_beyond_the_limit_wait_until_one_ends() {
    let site = site();
    let limits = limits();
    let max = limits.max_connections;
    assert_eq!(max, istar_serve::MAX_CONNECTIONS);
    let addr = start(&site.root, limits);
    let mut open: Vec<TcpStream> = (0..max).map(|_| TcpStream::connect(addr).unwrap()).collect();
    std::thread::sleep(Duration::from_millis(200));
    // One more is held: it connects (the listen backlog) but gets no answer while 64 are open.
    let mut extra = TcpStream::connect(addr).unwrap();
    extra.write_all(b"GET / HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").unwrap();
    extra.set_read_timeout(Some(Duration::from_millis(400))).unwrap();
    let mut byte = [0u8; 1];
    let held = extra.read(&mut byte);
    assert!(
        matches!(&held, Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut)),
        "answered beyond the limit: {held:?}"
    );
    // When one of them closes, it is answered.
    drop(open.pop());
    extra.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    assert_eq!(parse(&read_all(&mut extra)).status, 200);
    drop(open);
}
