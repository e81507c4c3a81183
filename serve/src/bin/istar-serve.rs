//! `istar-serve`: serves the browser demo's `www/` (see the library's documentation for what
//! is served and the limits). `bash scripts/demo.sh` builds the wasm and runs this.
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

/// The browser demo's file server: www/ over HTTP on 127.0.0.1 (Ctrl-C stops it).
#[derive(Parser)]
#[command(version)]
struct Args {
    /// Address to serve on (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:8000")]
    addr: String,
    /// The folder to serve (default: the repository's www/, else ./www).
    #[arg(long)]
    root: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let root = args.root.unwrap_or_else(istar_serve::default_root);
    if !root.join("pkg/istar_web_bg.wasm").is_file() {
        eprintln!("istar-serve: {} has no pkg/istar_web_bg.wasm yet: build it with `bash scripts/build-web.sh`", root.display());
    }
    match istar_serve::serve("istar-serve", &args.addr, &root) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("istar-serve: {e}");
            ExitCode::FAILURE
        }
    }
}
