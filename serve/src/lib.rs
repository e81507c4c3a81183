//! `istar-serve`: the browser demo's static file server. It serves `www/` (the page, the
//! widget, the wasm and the weights) over HTTP/1.1 on 127.0.0.1 by default, and depends on
//! nothing of `istar-core`, so a fresh clone serves the page without compiling the training
//! stack (`bash scripts/demo.sh`; `istar demo` calls [`serve`] too).
//!
//! The files are answered by tower-http's [`ServeDir`]: precompressed `.br` / `.gz` copies by
//! the request's `Accept-Encoding`, single byte ranges (206), `Last-Modified` with
//! `If-Modified-Since` (304; ServeDir sends no ETag), HEAD, and the MIME type from
//! `mime_guess` (`application/wasm` for `.wasm`). Connections are hyper 1's HTTP/1 server
//! (`hyper::server::conn::http1`) on tokio, driven here directly rather than through axum:
//! the limits below are settings of that connection builder (`max_header_size`,
//! `max_headers`, `header_read_timeout`), which `axum::serve` does not expose, and the one
//! route needs no router, so axum would only add a dependency on top of the same hyper.
//! tiny_http was not taken: it has no precompressed files, ranges or conditional requests,
//! which would have had to be written here again.
//!
//! What this layer adds to ServeDir:
//! - nothing outside the root is served: ServeDir refuses `..` and absolute components but
//!   follows symbolic links, so every request is first resolved as ServeDir will resolve it
//!   (percent-decoded, `index.html` in a folder, the `.br` / `.gz` copies) and answered 404
//!   when any of those files canonicalizes outside the canonical root (see [`permitted`]);
//!   a link that stays inside is served. The check and the open are two steps: someone who
//!   can rewrite links inside the root between them could race it, and could as well
//!   change the files served.
//! - the limits ([`Limits`], defaults below): a request head (request line and headers) of
//!   more than [`MAX_HEAD`] bytes or [`MAX_HEADERS`] header lines is answered by hyper with
//!   `431 Request Header Fields Too Large` and the connection closed; a client that has not
//!   sent a whole head [`HEADER_TIMEOUT`] after the connection opened (or after its previous
//!   answer, on a kept-alive connection) is dropped without an answer; a client that takes
//!   no bytes of an answer for [`WRITE_STALL`] is dropped; at most [`MAX_CONNECTIONS`] are
//!   served at once, and further ones wait in the listen backlog until one ends (they are not
//!   refused: a browser gets its file late rather than a broken page).
//! - `Cache-Control: no-cache` on every answer (the browser revalidates, so a rebuilt wasm is
//!   picked up), `Vary: Accept-Encoding` on files, `405 Method Not Allowed` with
//!   `Allow: GET, HEAD` for any other method.
use http_body_util::{Either, Full};
use hyper::body::{Bytes, Incoming};
use hyper::header::{HeaderValue, ALLOW, CACHE_CONTROL, CONTENT_TYPE, VARY};
use hyper::{Method, Request, Response, StatusCode};
use hyper_util::rt::{TokioIo, TokioTimer};
use percent_encoding::percent_decode_str;
use std::convert::Infallible;
use std::future::Future;
use std::io::{self, Write};
use std::net::SocketAddr;
use std::path::{Component, Path, PathBuf};
use std::pin::Pin;
use std::sync::Arc;
use std::task::{ready, Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::net::{TcpListener, TcpStream, ToSocketAddrs};
use tokio::sync::Semaphore;
use tokio::time::Sleep;
use tower_http::services::fs::ServeFileSystemResponseBody as ResponseBody;
use tower_http::services::ServeDir;

/// The most a request head (request line and headers) may take, in bytes; 431 beyond.
pub const MAX_HEAD: usize = 16 * 1024;
/// The most header lines a request may have; 431 beyond.
pub const MAX_HEADERS: usize = 100;
/// How long a client may take to send a whole request head; it is dropped after that.
pub const HEADER_TIMEOUT: Duration = Duration::from_secs(10);
/// How long an answer may wait on a client that takes none of its bytes; dropped after that.
pub const WRITE_STALL: Duration = Duration::from_secs(30);
/// Connections served at once; further ones wait to be accepted until one ends.
pub const MAX_CONNECTIONS: usize = 64;
/// After an error answer (431, 400), what the client still sends is read and dropped for at
/// most this long and this much before the socket closes: closing with unread input would
/// reset the connection, and the reset can overtake the answer.
const LINGER: Duration = Duration::from_secs(1);
const LINGER_BYTES: u64 = 64 * 1024;

/// The server's limits; [`Limits::default`] is the constants above (tests shorten them).
#[derive(Clone, Debug)]
pub struct Limits {
    pub max_head: usize,
    pub max_headers: usize,
    pub header_timeout: Duration,
    pub write_stall: Duration,
    pub max_connections: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_head: MAX_HEAD,
            max_headers: MAX_HEADERS,
            header_timeout: HEADER_TIMEOUT,
            write_stall: WRITE_STALL,
            max_connections: MAX_CONNECTIONS,
        }
    }
}

/// The repository's `www/` (beside this crate), or `www/` of the current folder when the
/// binary runs away from the checkout it was built in.
pub fn default_root() -> PathBuf {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../www");
    if repo.is_dir() {
        repo
    } else {
        PathBuf::from("www")
    }
}

/// Serves `root` on `addr` until the process ends: binds, prints where (the lines [`Server::announce`]
/// prints, after `label`), then answers. Blocks the calling thread (its own tokio runtime).
pub fn serve(label: &str, addr: &str, root: &Path) -> Result<(), String> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(|e| format!("cannot start tokio: {e}"))?;
    rt.block_on(async {
        let server =
            Server::bind(addr, root, Limits::default()).await.map_err(|e| format!("cannot serve {} on {addr}: {e}", root.display()))?;
        server.announce(label).map_err(|e| e.to_string())?;
        server.run().await.map_err(|e| e.to_string())
    })
}

/// A bound listener and the folder it serves.
pub struct Server {
    listener: TcpListener,
    state: Arc<State>,
    limits: Limits,
}

struct State {
    /// The canonical root: what every served file must canonicalize inside.
    root: PathBuf,
    dir: ServeDir,
    http: hyper::server::conn::http1::Builder,
}

impl Server {
    /// Binds `addr` (port 0: any free port) to serve `root`, which must be a folder.
    pub async fn bind(addr: impl ToSocketAddrs, root: &Path, limits: Limits) -> io::Result<Server> {
        let root = std::fs::canonicalize(root)?;
        if !root.is_dir() {
            return Err(io::Error::new(io::ErrorKind::NotADirectory, format!("{} is not a folder", root.display())));
        }
        let listener = TcpListener::bind(addr).await?;
        let mut http = hyper::server::conn::http1::Builder::new();
        http.timer(TokioTimer::new())
            .max_header_size(limits.max_head)
            .max_headers(limits.max_headers)
            .header_read_timeout(limits.header_timeout);
        let dir = ServeDir::new(&root).precompressed_br().precompressed_gzip();
        Ok(Server { listener, state: Arc::new(State { root, dir, http }), limits })
    }

    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// The canonical folder served.
    pub fn root(&self) -> &Path {
        &self.state.root
    }

    /// Prints where the demo is (`<label>: serving <root> at http://<addr>/`, the page's URL,
    /// the widgets' URL) and flushes: scripts and tests read these lines.
    pub fn announce(&self, label: &str) -> io::Result<()> {
        let local = self.local_addr()?;
        let mut out = io::stdout().lock();
        writeln!(out, "{label}: serving {} at http://{local}/", self.root().display())?;
        writeln!(out, "  the demo page:        http://{local}/index.html")?;
        writeln!(out, "  two embedded widgets: http://{local}/embed.html")?;
        out.flush()
    }

    /// Accepts and answers connections until an error of the listener itself (a failed accept,
    /// e.g. out of file descriptors, is retried after a pause).
    pub async fn run(self) -> io::Result<()> {
        let slots = Arc::new(Semaphore::new(self.limits.max_connections));
        loop {
            // A slot first, then the connection: beyond the limit, clients wait in the backlog.
            let slot = slots.clone().acquire_owned().await.map_err(io::Error::other)?;
            let stream = match self.listener.accept().await {
                Ok((stream, _)) => stream,
                Err(_) => {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            };
            let (state, write_stall) = (self.state.clone(), self.limits.write_stall);
            tokio::spawn(async move {
                connection(stream, state, write_stall).await;
                drop(slot);
            });
        }
    }
}

async fn connection(stream: TcpStream, state: Arc<State>, write_stall: Duration) {
    let _ = stream.set_nodelay(true);
    let mut io = TokioIo::new(WriteStall { inner: stream, limit: write_stall, timer: None });
    let service = {
        let state = state.clone();
        hyper::service::service_fn(move |req| answer(state.clone(), req))
    };
    if state.http.serve_connection(&mut io, service).await.is_err() {
        let mut stream = io.into_inner().inner;
        let _ = stream.shutdown().await;
        let (mut rest, mut sink) = ((&mut stream).take(LINGER_BYTES), tokio::io::sink());
        let _ = tokio::time::timeout(LINGER, tokio::io::copy(&mut rest, &mut sink)).await;
    }
}

type Body = Either<ResponseBody, Full<Bytes>>;

fn text(status: StatusCode, body: &'static str) -> Response<Body> {
    let mut res = Response::new(Either::Right(Full::new(Bytes::from_static(body.as_bytes()))));
    *res.status_mut() = status;
    res.headers_mut().insert(CONTENT_TYPE, HeaderValue::from_static("text/plain; charset=utf-8"));
    res
}

async fn answer(state: Arc<State>, req: Request<Incoming>) -> Result<Response<Body>, Infallible> {
    let mut res = if req.method() != Method::GET && req.method() != Method::HEAD {
        let mut res = text(StatusCode::METHOD_NOT_ALLOWED, "only GET and HEAD\n");
        res.headers_mut().insert(ALLOW, HeaderValue::from_static("GET, HEAD"));
        res
    } else if !permitted_async(state.root.clone(), req.uri().path().to_owned()).await {
        text(StatusCode::NOT_FOUND, "not found\n")
    } else {
        match state.dir.clone().try_call(req).await {
            Ok(res) => {
                let mut res = res.map(Either::Left);
                if res.status().is_success() || res.status() == StatusCode::NOT_MODIFIED {
                    res.headers_mut().insert(VARY, HeaderValue::from_static("accept-encoding"));
                }
                res
            }
            Err(_) => text(StatusCode::INTERNAL_SERVER_ERROR, "cannot read the file\n"),
        }
    };
    res.headers_mut().insert(CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    Ok(res)
}

async fn permitted_async(root: PathBuf, path: String) -> bool {
    tokio::task::spawn_blocking(move || permitted(&root, &path)).await.unwrap_or(false)
}

/// Whether ServeDir may answer the request path `uri_path` (as sent, percent-encoded) from
/// the canonical folder `root`: the path is decoded and joined as ServeDir does (invalid
/// UTF-8 after decoding, `..`, a root or a prefix component: refused), a folder stands for its
/// `index.html`, and that file, the folder, and the file's `.br` / `.gz` copies where they
/// exist must all canonicalize inside `root` (so that a symbolic link leading out is refused
/// and one that stays inside is served). A path that names nothing is refused (404) too.
pub fn permitted(root: &Path, uri_path: &str) -> bool {
    let Ok(decoded) = percent_decode_str(uri_path.trim_start_matches('/')).decode_utf8() else {
        return false;
    };
    let mut path = root.to_path_buf();
    for c in Path::new(&*decoded).components() {
        match c {
            Component::Normal(name) => path.push(name),
            Component::CurDir => {}
            Component::ParentDir | Component::RootDir | Component::Prefix(_) => return false,
        }
    }
    let inside = |p: &Path| p.canonicalize().is_ok_and(|c| c.starts_with(root));
    // `symlink_metadata` fails on a NUL byte, a missing file, a file used as a folder.
    let file = match std::fs::symlink_metadata(&path) {
        Err(_) => return false,
        Ok(_) if !inside(&path) => return false,
        Ok(_) if path.is_dir() => path.join("index.html"),
        Ok(_) => path,
    };
    if std::fs::symlink_metadata(&file).is_err() || !inside(&file) {
        return false;
    }
    ["br", "gz"].iter().all(|ext| {
        let mut copy = file.clone().into_os_string();
        copy.push(".");
        copy.push(ext);
        let copy = PathBuf::from(copy);
        std::fs::symlink_metadata(&copy).is_err() || inside(&copy)
    })
}

/// A stream whose writes fail with `TimedOut` once the peer has taken nothing for `limit`.
struct WriteStall {
    inner: TcpStream,
    limit: Duration,
    timer: Option<Pin<Box<Sleep>>>,
}

impl WriteStall {
    /// What a write that made progress (`Ready`) or not (`Pending`) becomes.
    fn watch<T>(&mut self, cx: &mut Context<'_>, polled: Poll<io::Result<T>>) -> Poll<io::Result<T>> {
        if polled.is_ready() {
            self.timer = None;
            return polled;
        }
        let limit = self.limit;
        let timer = self.timer.get_or_insert_with(|| Box::pin(tokio::time::sleep(limit)));
        ready!(timer.as_mut().poll(cx));
        Poll::Ready(Err(io::Error::new(io::ErrorKind::TimedOut, "the client takes no data")))
    }
}

impl AsyncRead for WriteStall {
    fn poll_read(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl AsyncWrite for WriteStall {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        let polled = Pin::new(&mut self.inner).poll_write(cx, buf);
        self.watch(cx, polled)
    }

    fn poll_write_vectored(mut self: Pin<&mut Self>, cx: &mut Context<'_>, bufs: &[io::IoSlice<'_>]) -> Poll<io::Result<usize>> {
        let polled = Pin::new(&mut self.inner).poll_write_vectored(cx, bufs);
        self.watch(cx, polled)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let polled = Pin::new(&mut self.inner).poll_flush(cx);
        self.watch(cx, polled)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::permitted;

    #[test]
    fn odd_paths_are_refused_without_panicking() {
        let root = std::env::temp_dir().canonicalize().unwrap();
        for p in
            ["/%ff", "/%a\u{e9}", "/a%00b", "/%2e%2e/", "/..%2f..%2fetc/passwd", "/%2fetc/passwd", "//etc/passwd", "/..\\..\\etc/passwd"]
        {
            assert!(!permitted(&root, p), "{p}");
        }
    }
}
