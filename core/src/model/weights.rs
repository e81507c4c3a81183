//! Weight files: the model's configuration and its parameters (a burnpack record), in one
//! checked container. Loading refuses a truncated, corrupted or mismatched file with a
//! message that says which.
//!
//! Layout (little endian): `b"ISTARWT1"`, `u32` config length, the configuration as JSON,
//! `u64` burnpack length, the burnpack bytes, `u64` FNV-1a checksum of everything before it.
//!
//! The int8 layout ([`to_bytes_int8`], for shipping: 28% of the full-precision file, 56% of the
//! half-precision one): `b"ISTARWQ8"`, `u32` config length, the configuration as JSON, `u32`
//! block length `B`, `u32` tensor count, then every float parameter in the model's visiting
//! order as `u8` rank, `rank × u32` dimensions and, for each run of `B` consecutive elements
//! (the last may be shorter), its `f32` scale and the run's `i8` values; then the `u64` FNV-1a
//! checksum. Element `k · scale` is what [`quantize_int8_blocks`] rounds it to, so the file
//! loads exactly what `istar eval --quantize int8-block32` measured.
#[allow(unused_imports)]
use crate::prelude::*;
use burn::module::{Module, ModuleMapper, Param};
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device, FloatDType, Tensor};
use core::fmt;

use super::{IstarConfig, IstarModel};

/// First bytes of every weight file.
pub const MAGIC: &[u8; 8] = b"ISTARWT1";

/// First bytes of an int8 weight file ([`to_bytes_int8`]).
pub const MAGIC_INT8: &[u8; 8] = b"ISTARWQ8";

/// Elements per scale in an int8 weight file (as GGML's Q8_0): the block length that
/// `istar eval --quantize int8-block32` measured.
pub const INT8_BLOCK: usize = 32;

/// Largest rank a tensor of an int8 weight file may declare.
const MAX_RANK: usize = 8;

/// How a weight file stores its parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// Full precision: training checkpoints and run outputs ([`to_bytes`]).
    F32,
    /// IEEE half precision ([`to_bytes_half`]).
    F16,
    /// 8-bit integers with one `f32` scale per [`INT8_BLOCK`] elements ([`to_bytes_int8`]).
    Int8Block32,
}

impl Precision {
    /// Every precision, in the order of their names.
    pub const ALL: [Precision; 3] = [Precision::F32, Precision::F16, Precision::Int8Block32];

    /// The name the command line takes.
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::F16 => "f16",
            Precision::Int8Block32 => "int8-block32",
        }
    }

    /// The precision of a name, or a message listing the names.
    pub fn from_name(name: &str) -> Result<Precision, String> {
        Precision::ALL.into_iter().find(|p| p.name() == name).ok_or_else(|| {
            let names: Vec<_> = Precision::ALL.iter().map(|p| p.name()).collect();
            format!("unknown precision {name:?}: one of {}", names.join(", "))
        })
    }
}

/// Serialises a model in the given precision.
pub fn to_bytes_as(model: &IstarModel, precision: Precision) -> Result<Vec<u8>, WeightsError> {
    match precision {
        Precision::F32 => to_bytes(model),
        Precision::F16 => to_bytes_half(model),
        Precision::Int8Block32 => to_bytes_int8(model),
    }
}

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
    let s = int8_step(v);
    if s == 0.0 || !s.is_finite() {
        return;
    }
    for x in v.iter_mut() {
        *x = int8_level(*x, s) as f32 * s;
    }
}

/// The step of `v`'s 255 levels: its largest magnitude over 127.
fn int8_step(v: &[f32]) -> f32 {
    v.iter().fold(0.0f32, |m, x| m.max(x.abs())) / 127.0
}

/// The level `k` in -127..=127 whose `k · step` is nearest `x` (0 for a zero step).
fn int8_level(x: f32, step: f32) -> i8 {
    if step == 0.0 {
        return 0;
    }
    (x / step).round().clamp(-127.0, 127.0) as i8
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
    if bytes.starts_with(MAGIC_INT8) {
        return parse_int8(bytes).map(|(cfg, _, _)| cfg);
    }
    parse(bytes).map(|(cfg, _)| cfg)
}

fn take<'a>(bytes: &'a [u8], at: &mut usize, n: usize) -> Result<&'a [u8], WeightsError> {
    let end = at.checked_add(n).ok_or(WeightsError::Truncated { needed: usize::MAX, got: bytes.len() })?;
    let s = bytes.get(*at..end).ok_or(WeightsError::Truncated { needed: end, got: bytes.len() })?;
    *at = end;
    Ok(s)
}

fn parse(bytes: &[u8]) -> Result<(IstarConfig, &[u8]), WeightsError> {
    if !bytes.starts_with(MAGIC) {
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

/// Loads a model from a weight file's bytes (full or half precision, or int8; always loaded
/// as f32). With `expect`, the file must hold exactly that configuration.
pub fn from_bytes(bytes: &[u8], device: &Device, expect: Option<&IstarConfig>) -> Result<IstarModel, WeightsError> {
    let expected = |cfg: &IstarConfig| match expect {
        Some(e) if describe(e) != describe(cfg) => Err(WeightsError::Mismatch { expected: describe(e), found: describe(cfg) }),
        _ => Ok(()),
    };
    if bytes.starts_with(MAGIC_INT8) {
        let (cfg, tensors, block) = parse_int8(bytes)?;
        expected(&cfg)?;
        return load_int8(&cfg, &tensors, block, device);
    }
    let (cfg, pack) = parse(bytes)?;
    expected(&cfg)?;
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

/// Every float parameter's dimensions and values, in the model's visiting order.
struct CollectParams(Vec<(Vec<usize>, Vec<f32>)>);

impl burn::module::ModuleVisitor for CollectParams {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        self.0.push((t.shape().to_vec(), super::tensors::to_vec(t)));
    }
}

/// Serialises a model with every float parameter in 8 bits, one `f32` scale per
/// [`INT8_BLOCK`] consecutive elements (the layout is in the module's documentation): about
/// 28% of the full-precision file. Loading gives back exactly the model that
/// [`fake_quantize_int8_blocks`] makes of this one with the same block.
pub fn to_bytes_int8(model: &IstarModel) -> Result<Vec<u8>, WeightsError> {
    let cfg = serde_json::to_vec(&model.cfg).map_err(|e| WeightsError::BadConfig(e.to_string()))?;
    let mut params = CollectParams(Vec::new());
    model.visit(&mut params);
    let elements: usize = params.0.iter().map(|(_, v)| v.len()).sum();
    let mut out = Vec::with_capacity(8 + 4 + cfg.len() + 8 + elements + elements / INT8_BLOCK * 4 + params.0.len() * 40 + 8);
    out.extend_from_slice(MAGIC_INT8);
    out.extend_from_slice(&(cfg.len() as u32).to_le_bytes());
    out.extend_from_slice(&cfg);
    out.extend_from_slice(&(INT8_BLOCK as u32).to_le_bytes());
    out.extend_from_slice(&(params.0.len() as u32).to_le_bytes());
    for (i, (dims, values)) in params.0.iter().enumerate() {
        if let Some(x) = values.iter().find(|x| !x.is_finite()) {
            return Err(WeightsError::Record(format!("parameter {i} holds {x}: only finite weights can be stored in int8")));
        }
        out.push(dims.len() as u8);
        for d in dims {
            out.extend_from_slice(&(*d as u32).to_le_bytes());
        }
        // The levels and steps of quantize_int8_blocks, so that loading gives its model.
        for block in values.chunks(INT8_BLOCK) {
            let step = int8_step(block);
            out.extend_from_slice(&step.to_le_bytes());
            out.extend(block.iter().map(|x| int8_level(*x, step) as u8));
        }
    }
    Ok(seal(out))
}

/// An int8 file's configuration and, per tensor, its dimensions and its bytes (scales and
/// values, checked to be exactly as long as the dimensions need), after checking the checksum.
#[allow(clippy::type_complexity)]
fn parse_int8(bytes: &[u8]) -> Result<(IstarConfig, Vec<(Vec<usize>, &[u8])>, usize), WeightsError> {
    let mut at = MAGIC_INT8.len();
    let u32_at = |at: &mut usize| -> Result<u32, WeightsError> { Ok(u32::from_le_bytes(take(bytes, at, 4)?.try_into().unwrap_or([0; 4]))) };
    let cfg_len = u32_at(&mut at)? as usize;
    let cfg_bytes = take(bytes, &mut at, cfg_len)?;
    let block = u32_at(&mut at)? as usize;
    let count = u32_at(&mut at)? as usize;
    // The checksum first, so that a corrupted file is called corrupted, not malformed.
    let body_end = bytes.len().checked_sub(8).filter(|e| *e >= at).ok_or(WeightsError::Truncated { needed: at + 8, got: bytes.len() })?;
    let sum = u64::from_le_bytes(bytes[body_end..].try_into().unwrap_or([0; 8]));
    if fnv1a(&bytes[..body_end]) != sum {
        return Err(WeightsError::Corrupted);
    }
    let cfg = IstarConfig::from_json(cfg_bytes).map_err(WeightsError::BadConfig)?;
    cfg.validate().map_err(|e| WeightsError::BadConfig(e.to_string()))?;
    if block == 0 {
        return Err(WeightsError::Record("the int8 block length is 0".into()));
    }
    let body = &bytes[..body_end];
    // Every tensor takes at least its rank byte: a count beyond the bytes left is refused
    // before anything is allocated for it.
    if count > body.len() - at {
        return Err(WeightsError::Truncated { needed: at + count, got: body.len() });
    }
    let mut tensors = Vec::with_capacity(count);
    for i in 0..count {
        let rank = take(body, &mut at, 1)?[0] as usize;
        if rank == 0 || rank > MAX_RANK {
            return Err(WeightsError::Record(format!("tensor {i} has rank {rank} (1 to {MAX_RANK} allowed)")));
        }
        let mut dims = Vec::with_capacity(rank);
        for _ in 0..rank {
            dims.push(u32::from_le_bytes(take(body, &mut at, 4)?.try_into().unwrap_or([0; 4])) as usize);
        }
        let n = dims.iter().try_fold(1usize, |n, d| n.checked_mul(*d));
        let len = n.and_then(|n| n.div_ceil(block).checked_mul(4).and_then(|s| s.checked_add(n)));
        let len = len.ok_or(WeightsError::Record(format!("tensor {i}'s dimensions {dims:?} overflow")))?;
        tensors.push((dims, take(body, &mut at, len)?));
    }
    if at != body.len() {
        return Err(WeightsError::Record(format!("{} bytes after the last tensor", body.len() - at)));
    }
    Ok((cfg, tensors, block))
}

/// Puts the int8 file's tensors, dequantised, into the parameters of a model of `cfg`, in
/// visiting order; every shape must match.
fn load_int8(cfg: &IstarConfig, tensors: &[(Vec<usize>, &[u8])], block: usize, device: &Device) -> Result<IstarModel, WeightsError> {
    let model = IstarModel::init(cfg, device).map_err(|e| WeightsError::BadConfig(e.to_string()))?;
    // The configuration's parameters must be the file's, counted before any is allocated.
    let mut count = CountParams(0);
    model.visit(&mut count);
    let stored: u64 = tensors.iter().map(|(d, _)| d.iter().product::<usize>() as u64).sum();
    if count.0 != stored {
        return Err(WeightsError::Record(format!("the configuration has {} parameters, the file holds {stored}", count.0)));
    }
    struct Fill<'a> {
        tensors: core::slice::Iter<'a, (Vec<usize>, &'a [u8])>,
        block: usize,
        index: usize,
        error: Option<String>,
    }
    impl ModuleMapper for Fill<'_> {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let i = self.index;
            self.index += 1;
            let shape = param.lazy_shape();
            let Some((dims, bytes)) = self.tensors.next() else {
                self.error.get_or_insert(format!("the file holds {i} tensors, the model has more"));
                return param;
            };
            if self.error.is_some() {
                return param;
            }
            if dims.as_slice() != shape.as_slice() {
                self.error = Some(format!("tensor {i}: the model's shape is {:?}, the file's {dims:?}", shape.as_slice()));
                return param;
            }
            let n: usize = dims.iter().product();
            let mut values = Vec::with_capacity(n);
            let mut rest = *bytes;
            while values.len() < n {
                let m = self.block.min(n - values.len());
                let scale = f32::from_le_bytes(rest[..4].try_into().unwrap_or([0; 4]));
                values.extend(rest[4..4 + m].iter().map(|k| *k as i8 as f32 * scale));
                rest = &rest[4 + m..];
            }
            if let Some(x) = values.iter().find(|x| !x.is_finite()) {
                self.error = Some(format!("tensor {i} holds {x}"));
                return param;
            }
            let device = param.lazy_device();
            let id = param.id;
            let tensor = Tensor::from_data(burn::tensor::TensorData::new(values, shape), &device);
            param.transform_for_load(tensor, id)
        }
    }
    let mut fill = Fill { tensors: tensors.iter(), block, index: 0, error: None };
    let model = model.map(&mut fill);
    if let Some(e) = fill.error {
        return Err(WeightsError::Record(e));
    }
    if fill.tensors.next().is_some() {
        return Err(WeightsError::Record(format!("the file holds {} tensors, the model {}", tensors.len(), fill.index)));
    }
    Ok(model)
}

/// Writes a weight file: to a temporary file next to it, then renamed over it, so that a
/// crash or a full disk never leaves a half-written file under the final name.
#[cfg(feature = "std")]
pub fn save(model: &IstarModel, path: &std::path::Path) -> Result<(), WeightsError> {
    write_file(&to_bytes(model)?, path)
}

/// As [`save`], in the given precision ([`to_bytes_as`]).
#[cfg(feature = "std")]
pub fn save_as(model: &IstarModel, path: &std::path::Path, precision: Precision) -> Result<(), WeightsError> {
    write_file(&to_bytes_as(model, precision)?, path)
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
