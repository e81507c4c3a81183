//! The fuzz targets' smoke run on the stable toolchain: every target of `fuzz/` (the same
//! checks, `fuzz/checks.rs`) on its seeds, its committed corpus and seeded mutations of them,
//! a few seconds each, with an allocator that fails any single allocation above 16 MB. The
//! long runs are libFuzzer's (`bash scripts/fuzz.sh`), figures in `docs/results/reliability.md`.
//!
//! `ISTAR_FUZZ_WRITE_SEEDS=1 cargo test -p istar-tests --test fuzz` writes the seeds into
//! `fuzz/corpus/<target>/`, where libFuzzer starts from them.
#[path = "../fuzz/checks.rs"]
mod checks;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The system allocator, recording the largest single allocation.
struct Largest;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Largest {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Largest = Largest;

/// Time per target (the six together stay under 30 s).
const BUDGET: Duration = Duration::from_secs(4);
/// Mutations per target at most.
const MUTATIONS: usize = 200_000;

fn corpus_dir(target: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus").join(target)
}

/// libFuzzer-like mutations: bit flips, byte changes, insertions, deletions, interesting
/// values, splices of two inputs and truncations.
fn mutate(rng: &mut ChaCha8Rng, base: &[u8], other: &[u8]) -> Vec<u8> {
    let mut v = base.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        let n = v.len();
        match rng.random_range(0..8) {
            0 if n > 0 => {
                let i = rng.random_range(0..n);
                v[i] ^= 1 << rng.random_range(0..8);
            }
            1 if n > 0 => {
                let i = rng.random_range(0..n);
                v[i] = rng.random();
            }
            2 => {
                let i = rng.random_range(0..=n);
                let k = rng.random_range(1..=8);
                let bytes: Vec<u8> = (0..k).map(|_| rng.random()).collect();
                v.splice(i..i, bytes);
            }
            3 if n > 0 => {
                let i = rng.random_range(0..n);
                let k = rng.random_range(1..=(n - i).min(16));
                v.drain(i..i + k);
            }
            4 if n >= 4 => {
                let i = rng.random_range(0..=n - 4);
                let x = [0u32, 1, 0x7f, 0x80, 0xff, 0xffff, 0x7fff_ffff, 0xffff_ffff][rng.random_range(0..8)];
                v[i..i + 4].copy_from_slice(&x.to_le_bytes());
            }
            5 if !other.is_empty() => {
                let i = rng.random_range(0..=n);
                let j = rng.random_range(0..other.len());
                v.truncate(i);
                v.extend_from_slice(&other[j..]);
            }
            6 if n > 0 => v.truncate(rng.random_range(0..n)),
            _ => {
                let i = rng.random_range(0..=n);
                let k = rng.random_range(0..=2);
                let s = ["{", "}", "\"", "%", "\u{e9}", "\0", "the", "9e999", "-1", "[", "]", ",", "{0}"][rng.random_range(0..13)];
                for _ in 0..k {
                    v.splice(i..i, s.bytes());
                }
            }
        }
    }
    v
}

#[test]
fn every_fuzz_target_holds_on_seeds_corpus_and_mutations() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let write = std::env::var_os("ISTAR_FUZZ_WRITE_SEEDS").is_some();
    let mut report = Vec::new();
    for (name, check) in checks::TARGETS {
        let seeds = checks::seeds(name);
        assert!(!seeds.is_empty(), "{name} has seeds");
        if write {
            let dir = corpus_dir(name);
            std::fs::create_dir_all(&dir).unwrap();
            for (i, s) in seeds.iter().enumerate() {
                std::fs::write(dir.join(format!("seed-{i}")), s).unwrap();
            }
        }
        let mut inputs = seeds;
        if let Ok(dir) = std::fs::read_dir(corpus_dir(name)) {
            let mut files: Vec<PathBuf> = dir.filter_map(|e| e.ok().map(|e| e.path())).collect();
            files.sort();
            inputs.extend(files.iter().filter_map(|f| std::fs::read(f).ok()));
        }
        inputs.push(Vec::new());
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let started = Instant::now();
        let (mut run, mut accepted) = (0, 0);
        let next = |rng: &mut ChaCha8Rng, k: usize| -> Vec<u8> {
            if k < inputs.len() {
                return inputs[k].clone();
            }
            let a = &inputs[rng.random_range(0..inputs.len())];
            let b = &inputs[rng.random_range(0..inputs.len())];
            mutate(rng, a, b)
        };
        while run < MUTATIONS && (run < 64 || started.elapsed() < BUDGET) {
            let input = next(&mut rng, run);
            LARGEST.store(0, Ordering::Relaxed);
            accepted += usize::from(check(&input));
            let largest = LARGEST.load(Ordering::Relaxed);
            assert!(
                largest <= checks::MAX_ALLOCATION,
                "{name}: input {run} ({} bytes, starting {:?}) allocated {largest} bytes at once",
                input.len(),
                &input[..input.len().min(64)]
            );
            run += 1;
        }
        report.push(format!("{name}: {run} inputs ({accepted} accepted) in {:.1} s", started.elapsed().as_secs_f64()));
    }
    eprintln!("{}", report.join("\n"));
}

/// Tests that measure the largest allocation run one at a time.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A weight file body: the magic, `cfg` as JSON, and `pack` as its record (the checksum is
/// appended by `weights::seal`).
fn weight_body(cfg: &serde_json::Value, pack: &[u8]) -> Vec<u8> {
    let json = serde_json::to_vec(cfg).unwrap();
    let mut b = istar_core::model::weights::MAGIC.to_vec();
    b.extend_from_slice(&(json.len() as u32).to_le_bytes());
    b.extend_from_slice(&json);
    b.extend_from_slice(&(pack.len() as u64).to_le_bytes());
    b.extend_from_slice(pack);
    b
}

#[test]
fn weight_files_whose_configuration_is_absurd_or_outgrows_the_record_are_refused_before_allocating() {
    use istar_core::model::{weights, Method};
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let model = checks::tiny_suite_model(Method::Goal);
    let file = weights::to_bytes_half(&model).unwrap();
    let cfg = serde_json::to_value(&model.cfg).unwrap();
    // The record of the tiny model, as the file holds it.
    let cfg_len = u32::from_le_bytes(file[8..12].try_into().unwrap()) as usize;
    let pack = &file[12 + cfg_len + 8..file.len() - 8];
    assert_eq!(weights::from_bytes(&weights::seal(weight_body(&cfg, pack)), &Default::default(), None).map(|_| ()), Ok(()));
    let with = |k: &str, v: serde_json::Value| {
        let mut c = cfg.clone();
        c[k] = v;
        weights::seal(weight_body(&c, pack))
    };
    let cases = [
        (with("n_heads", 0.into()), "n_heads is 0"),
        (with("graph_heads", 0.into()), "graph_heads is 0"),
        // Before the bounds, this took 63 s, one allocation of 1.9 GB and a 1 GB message.
        (with("n_layers", 1_000_000.into()), "n_layers is 1000000"),
        (with("d_model", (1u64 << 40).into()), "d_model is"),
        (with("temperature", serde_json::json!(0.0)), "temperature"),
        // Valid sizes, far more parameters than the record's bytes: refused before any is allocated.
        (with("vocab_size", 60_000.into()), "the configuration has"),
        (with("d_ff", 65_536.into()), "the configuration has"),
    ];
    for (bytes, why) in cases {
        LARGEST.store(0, Ordering::Relaxed);
        let started = Instant::now();
        let err = weights::from_bytes(&bytes, &Default::default(), None).map(|_| ()).expect_err(why).to_string();
        assert!(err.contains(why), "{why}: {err}");
        assert!(LARGEST.load(Ordering::Relaxed) <= checks::MAX_ALLOCATION, "{why}: {} bytes at once", LARGEST.load(Ordering::Relaxed));
        assert!(started.elapsed() < Duration::from_secs(5), "{why}: refused only after {:?}", started.elapsed());
    }
}
