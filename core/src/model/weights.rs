//! Weight files: the model's configuration and its parameters (a burnpack record), in one
//! checked container. Loading refuses a truncated, corrupted or mismatched file with a
//! message that says which.
//!
//! Layout (little endian): `b"ISTARWT1"`, `u32` config length, the configuration as JSON,
//! `u64` burnpack length, the burnpack bytes, `u64` FNV-1a checksum of everything before it.
#[allow(unused_imports)]
use crate::prelude::*;
use burn::module::{Module, ModuleMapper, Param};
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device, FloatDType, Tensor};
use core::fmt;

use super::{IstarConfig, IstarModel};

/// First bytes of every weight file.
pub const MAGIC: &[u8; 8] = b"ISTARWT1";

/// Why weights could not be written or read.
#[derive(Clone, Debug, PartialEq)]
pub enum WeightsError {
    /// Not an istar-rs weight file.
    BadMagic,
    /// The file ends before its declared contents.
    Truncated { needed: usize, got: usize },
    /// The checksum does not match: the file is corrupted.
    Corrupted,
    /// The embedded configuration cannot be read.
    BadConfig(String),
    /// The file holds another model than the one asked for.
    Mismatch { expected: String, found: String },
    /// The parameters do not fit the configuration.
    Record(String),
    /// Reading or writing the file failed.
    Io(String),
}

impl fmt::Display for WeightsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WeightsError::BadMagic => write!(f, "not an istar-rs weight file (bad magic bytes)"),
            WeightsError::Truncated { needed, got } => {
                write!(f, "weight file is truncated: needs at least {needed} bytes, has {got}")
            }
            WeightsError::Corrupted => write!(f, "weight file is corrupted (checksum mismatch)"),
            WeightsError::BadConfig(e) => write!(f, "weight file has an unreadable configuration: {e}"),
            WeightsError::Mismatch { expected, found } => {
                write!(f, "weight file holds a different model: expected {expected}, found {found}")
            }
            WeightsError::Record(e) => write!(f, "weight file parameters do not fit the model: {e}"),
            WeightsError::Io(e) => write!(f, "weight file: {e}"),
        }
    }
}

impl core::error::Error for WeightsError {}

/// FNV-1a, 64 bit: cheap, deterministic, enough to catch corruption.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ *b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

fn describe(cfg: &IstarConfig) -> String {
    serde_json::to_string(cfg).unwrap_or_else(|_| format!("{cfg:?}"))
}

/// Serialises a model: configuration + parameters.
pub fn to_bytes(model: &IstarModel) -> Result<Vec<u8>, WeightsError> {
    let cfg = serde_json::to_vec(&model.cfg).map_err(|e| WeightsError::BadConfig(e.to_string()))?;
    let pack = model.clone().into_record().into_bytes().map_err(|e| WeightsError::Record(format!("{e:?}")))?;
    let mut out = Vec::with_capacity(8 + 4 + cfg.len() + 8 + pack.len() + 8);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(cfg.len() as u32).to_le_bytes());
    out.extend_from_slice(&cfg);
    out.extend_from_slice(&(pack.len() as u64).to_le_bytes());
    out.extend_from_slice(&pack);
    Ok(seal(out))
}

/// Appends the checksum to a weight file's body (magic, configuration and record): what
/// [`to_bytes`] does last, and what the weight loader's fuzz target does to every input so
/// that it reaches the configuration and the record behind the checksum.
pub fn seal(mut body: Vec<u8>) -> Vec<u8> {
    let sum = fnv1a(&body);
    body.extend_from_slice(&sum.to_le_bytes());
    body
}

/// Counts parameter elements from their shapes, without initialising a lazy parameter.
struct CountParams(u64);

impl burn::module::ModuleVisitor for CountParams {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0 = self.0.saturating_add(param.lazy_shape().num_elements() as u64);
    }
}

/// Rounds every float parameter to IEEE half precision.
struct ToHalf;

impl ModuleMapper for ToHalf {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.map(|t| t.cast(FloatDType::F16))
    }
}

/// Serialises a model with its parameters stored in half precision: half the size, for the
/// shipped weights. Loading casts them back to the model's f32 (see [`from_bytes`]); training
/// checkpoints keep full precision ([`to_bytes`]) so that a resume is exact.
pub fn to_bytes_half(model: &IstarModel) -> Result<Vec<u8>, WeightsError> {
    to_bytes(&model.clone().map(&mut ToHalf))
}

/// Rounds every float parameter to 8-bit integers with one scale per tensor (its largest
/// magnitude over 127), or per block of `block` consecutive elements, and back: what an int8
/// weight file with such scales would load as. For measuring what such a file costs in
/// success before one is written (`istar eval --quantize int8|int8-block32`); the model stays
/// in f32.
struct FakeInt8 {
    block: Option<usize>,
}

impl ModuleMapper for FakeInt8 {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let block = self.block;
        param.map(|t| {
            let (shape, device) = (t.shape(), t.device());
            let mut v = super::tensors::to_vec(t);
            match block {
                Some(b) => quantize_int8_blocks(&mut v, b),
                None => quantize_int8(&mut v),
            }
            Tensor::from_data(burn::tensor::TensorData::new(v, shape), &device)
        })
    }
}

/// Rounds `v` in place to the 255 levels `k · s`, `k` in -127..=127, with `s` its largest
/// magnitude over 127 (all zeros stay zeros); the error of each element is at most `s / 2`.
pub fn quantize_int8(v: &mut [f32]) {
    let max = v.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    if max == 0.0 || !max.is_finite() {
        return;
    }
    let s = max / 127.0;
    for x in v.iter_mut() {
        *x = (*x / s).round().clamp(-127.0, 127.0) * s;
    }
}

/// [`quantize_int8`] on each block of `block` consecutive elements (the last one may be
/// shorter), each on its own scale: what an int8 file with one scale per block (as GGML's
/// Q8_0 with blocks of 32) would load as. The error of an element is at most half its
/// block's step.
pub fn quantize_int8_blocks(v: &mut [f32], block: usize) {
    for b in v.chunks_mut(block.max(1)) {
        quantize_int8(b);
    }
}

/// The model with every float parameter through [`quantize_int8`] (per tensor).
pub fn fake_quantize_int8(model: &IstarModel) -> IstarModel {
    model.clone().map(&mut FakeInt8 { block: None })
}

/// The model with every float parameter through [`quantize_int8_blocks`], blocks of `block`
/// consecutive elements of each tensor.
pub fn fake_quantize_int8_blocks(model: &IstarModel, block: usize) -> IstarModel {
    model.clone().map(&mut FakeInt8 { block: Some(block) })
}

/// The configuration stored in a weight file, after checking the container.
pub fn read_config(bytes: &[u8]) -> Result<IstarConfig, WeightsError> {
    parse(bytes).map(|(cfg, _)| cfg)
}

fn take<'a>(bytes: &'a [u8], at: &mut usize, n: usize) -> Result<&'a [u8], WeightsError> {
    let end = at.checked_add(n).ok_or(WeightsError::Truncated { needed: usize::MAX, got: bytes.len() })?;
    let s = bytes.get(*at..end).ok_or(WeightsError::Truncated { needed: end, got: bytes.len() })?;
    *at = end;
    Ok(s)
}

fn parse(bytes: &[u8]) -> Result<(IstarConfig, &[u8]), WeightsError> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(WeightsError::BadMagic);
    }
    let mut at = MAGIC.len();
    let cfg_len = u32::from_le_bytes(take(bytes, &mut at, 4)?.try_into().unwrap_or([0; 4])) as usize;
    let cfg_bytes = take(bytes, &mut at, cfg_len)?;
    let pack_len = u64::from_le_bytes(take(bytes, &mut at, 8)?.try_into().unwrap_or([0; 8]));
    let pack_len = usize::try_from(pack_len).map_err(|_| WeightsError::Truncated { needed: usize::MAX, got: bytes.len() })?;
    let pack = take(bytes, &mut at, pack_len)?;
    let body_end = at;
    let sum = u64::from_le_bytes(take(bytes, &mut at, 8)?.try_into().unwrap_or([0; 8]));
    if fnv1a(&bytes[..body_end]) != sum {
        return Err(WeightsError::Corrupted);
    }
    let cfg = IstarConfig::from_json(cfg_bytes).map_err(WeightsError::BadConfig)?;
    cfg.validate().map_err(|e| WeightsError::BadConfig(e.to_string()))?;
    Ok((cfg, pack))
}

/// Loads a model from a weight file's bytes (full or half precision, always loaded as f32).
/// With `expect`, the file must hold exactly that configuration.
pub fn from_bytes(bytes: &[u8], device: &Device, expect: Option<&IstarConfig>) -> Result<IstarModel, WeightsError> {
    let (cfg, pack) = parse(bytes)?;
    if let Some(e) = expect {
        if describe(e) != describe(&cfg) {
            return Err(WeightsError::Mismatch { expected: describe(e), found: describe(&cfg) });
        }
    }
    let model = IstarModel::init(&cfg, device).map_err(|e| WeightsError::BadConfig(e.to_string()))?;
    // Parameters are initialised lazily: a configuration is checked against the record's size
    // before any of them is allocated, so that a small file never allocates a large model.
    let mut count = CountParams(0);
    model.visit(&mut count);
    if count.0.saturating_mul(2) > pack.len() as u64 {
        return Err(WeightsError::Record(format!(
            "the configuration has {} parameters (at least {} bytes in half precision), the record holds {} bytes",
            count.0,
            count.0.saturating_mul(2),
            pack.len()
        )));
    }
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(pack.to_vec()))
        .map_err(|e| WeightsError::Record(format!("{e:?}")))?
        .cast_to_module_dtype();
    model.try_load_record(record).map_err(|e| WeightsError::Record(format!("{e:?}")))
}

/// Writes a weight file: to a temporary file next to it, then renamed over it, so that a
/// crash or a full disk never leaves a half-written file under the final name.
#[cfg(feature = "std")]
pub fn save(model: &IstarModel, path: &std::path::Path) -> Result<(), WeightsError> {
    write_file(&to_bytes(model)?, path)
}

/// As [`save`], with the parameters in half precision ([`to_bytes_half`]).
#[cfg(feature = "std")]
pub fn save_half(model: &IstarModel, path: &std::path::Path) -> Result<(), WeightsError> {
    write_file(&to_bytes_half(model)?, path)
}

#[cfg(feature = "std")]
fn write_file(bytes: &[u8], path: &std::path::Path) -> Result<(), WeightsError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".partial");
    let tmp = std::path::PathBuf::from(tmp);
    let io = |what: &str, e: std::io::Error| WeightsError::Io(format!("{what} {}: {e}", path.display()));
    std::fs::write(&tmp, bytes).map_err(|e| io("writing", e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io("renaming into place", e)
    })
}

/// Reads a weight file.
#[cfg(feature = "std")]
pub fn load(path: &std::path::Path, device: &Device, expect: Option<&IstarConfig>) -> Result<IstarModel, WeightsError> {
    let bytes = std::fs::read(path).map_err(|e| WeightsError::Io(format!("reading {}: {e}", path.display())))?;
    from_bytes(&bytes, device, expect)
}
