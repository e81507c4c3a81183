//! `istar demo`: builds the browser demo (web/ → www/pkg/) and serves `www/` over http on
//! 127.0.0.1 (`--addr` to bind elsewhere) with the `istar-serve` crate, the server that
//! `scripts/demo.sh` runs on its own; its documentation gives what it serves and its limits.
use clap::Args;
use std::path::{Path, PathBuf};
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
        // The CPU-only build (www/pkg-cpu/, what the page loads where WebGPU is missing or a
        // software renderer; in release, as scripts/demo.sh builds it: what visitors download
        // first), then the WebGPU one (www/pkg/).
        for features in ["cpu", "webgpu"] {
            let mut cmd = Command::new("bash");
            cmd.arg(repo_root().join("scripts/build-web.sh")).env("ISTAR_WEB_FEATURES", features);
            if a.release {
                cmd.env("ISTAR_WEB_PROFILE", "release").env("ISTAR_WASM_OPT", "1");
            } else if features == "cpu" {
                cmd.env("ISTAR_WEB_PROFILE", "release");
            }
            let status = cmd.status().map_err(|e| format!("cannot run scripts/build-web.sh: {e}"))?;
            if !status.success() {
                return Err("building the wasm failed (see above); run `bash scripts/setup.sh` if a tool is missing".into());
            }
        }
    }
    if !root.join("pkg/istar_web_bg.wasm").exists() && !root.join("pkg-cpu/istar_web_bg.wasm").exists() {
        return Err(format!("{} has neither pkg/ nor pkg-cpu/istar_web_bg.wasm: build them (drop --no-build)", root.display()));
    }
    istar_serve::serve("istar demo", &a.addr, &root)
}
