//! `istar demo`: builds the browser demo (web/ → www/pkg/) and serves `www/` over http on
//! 127.0.0.1 (a small static file server; `--addr` to bind elsewhere).
use clap::Args;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Component, Path, PathBuf};
use std::process::Command;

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
    for stream in listener.incoming() {
        let Ok(stream) = stream else { continue };
        let root = root.clone();
        std::thread::spawn(move || {
            let _ = serve(stream, &root);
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
    p.is_file().then_some(p)
}

fn serve(mut stream: TcpStream, root: &Path) -> std::io::Result<()> {
    let mut reader = BufReader::new(stream.try_clone()?);
    let mut line = String::new();
    reader.read_line(&mut line)?;
    let mut accept_encoding = String::new();
    loop {
        let mut h = String::new();
        if reader.read_line(&mut h)? == 0 || h == "\r\n" || h == "\n" {
            break;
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
    let mut h = format!("HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nCache-Control: no-cache\r\nConnection: close\r\n", body.len());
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
    use super::{percent_decode, precompressed};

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
