//! Validation of plain inputs and their padding into tensors + masks.

#[allow(unused_imports)]
use crate::prelude::*;
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};

use super::{IstarConfig, ModelError, PromptToken, StepInput};

/// `[a, b, c]` float tensor from a flat row-major vector.
pub fn float3(v: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// `[a, b]` float tensor from a flat row-major vector.
pub fn float2(v: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// `[a, b]` bool tensor from a flat row-major vector.
pub fn bool2(v: Vec<bool>, shape: [usize; 2], device: &Device) -> Tensor<2, Bool> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// The padding mask `[b, n]` of tokens that are all real: false everywhere.
pub fn no_padding(b: usize, n: usize, device: &Device) -> Tensor<2, Bool> {
    bool2(vec![false; b * n], [b, n], device)
}

/// `[a, b]` int tensor from a flat row-major vector.
pub fn int2(v: Vec<i64>, shape: [usize; 2], device: &Device) -> Tensor<2, Int> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// Reads a float tensor back as a flat vector.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 tensor data")
}

/// Validates one token list against the vocabulary and the sample's object slots.
pub fn validate_tokens(
    cfg: &IstarConfig,
    tokens: &[PromptToken],
    n_objects: usize,
    sample: usize,
    max_len: usize,
) -> Result<(), ModelError> {
    if tokens.is_empty() {
        return Err(ModelError::EmptyPrompt { sample });
    }
    if tokens.len() > max_len {
        return Err(ModelError::PromptTooLong { sample, len: tokens.len(), max: max_len });
    }
    for t in tokens {
        match *t {
            PromptToken::Word(w) if w as usize >= cfg.vocab_size => {
                return Err(ModelError::WordOutOfVocab { sample, word: w, vocab: cfg.vocab_size })
            }
            PromptToken::Object(slot) if slot >= n_objects => return Err(ModelError::MissingObject { sample, slot, objects: n_objects }),
            _ => {}
        }
    }
    Ok(())
}

/// Validates a batch of step inputs.
pub fn validate_batch(cfg: &IstarConfig, batch: &[StepInput]) -> Result<(), ModelError> {
    if batch.is_empty() {
        return Err(ModelError::EmptyBatch);
    }
    for (sample, s) in batch.iter().enumerate() {
        if s.objects.len() > cfg.max_objects {
            return Err(ModelError::TooManyObjects { sample, count: s.objects.len(), max: cfg.max_objects });
        }
        for (object, f) in s.objects.iter().enumerate() {
            if f.len() != cfg.obj_feat_dim {
                return Err(ModelError::ObjectFeatureLength { sample, object, len: f.len(), expected: cfg.obj_feat_dim });
            }
        }
        if s.proprio.len() != cfg.proprio_dim {
            return Err(ModelError::ProprioLength { sample, len: s.proprio.len(), expected: cfg.proprio_dim });
        }
        validate_tokens(cfg, &s.prompt, s.objects.len(), sample, cfg.max_prompt_len)?;
    }
    Ok(())
}

/// A batch of token lists, padded to the longest.
#[derive(Clone, Debug)]
pub struct TokenBatch {
    /// Word ids (0 at object/pad positions). `[B, L]`
    pub word_ids: Tensor<2, Int>,
    /// 1 where the token is an object reference. `[B, L, 1]`
    pub is_object: Tensor<3>,
    /// 1 where the token is a word. `[B, L, 1]`
    pub is_word: Tensor<3>,
    /// Features of the referenced object (0 elsewhere). `[B, L, F]`
    pub ref_feats: Tensor<3>,
    /// True at padding. `[B, L]`
    pub pad: Tensor<2, Bool>,
    /// 1 at real tokens. `[B, L]`
    pub valid: Tensor<2>,
    /// Real length per sample.
    pub lens: Vec<usize>,
}

/// Pads token lists (already validated) into tensors; `objects[b]` resolves object references.
pub fn token_batch(cfg: &IstarConfig, tokens: &[&[PromptToken]], objects: &[&[Vec<f32>]], device: &Device) -> TokenBatch {
    let b = tokens.len();
    let l = tokens.iter().map(|t| t.len()).max().unwrap_or(1).max(1);
    let f = cfg.obj_feat_dim;
    let mut ids = vec![0i64; b * l];
    let mut is_obj = vec![0f32; b * l];
    let mut is_word = vec![0f32; b * l];
    let mut feats = vec![0f32; b * l * f];
    let mut pad = vec![true; b * l];
    let mut valid = vec![0f32; b * l];
    for (bi, toks) in tokens.iter().enumerate() {
        for (li, t) in toks.iter().enumerate() {
            let k = bi * l + li;
            pad[k] = false;
            valid[k] = 1.0;
            match *t {
                PromptToken::Word(w) => {
                    ids[k] = w as i64;
                    is_word[k] = 1.0;
                }
                PromptToken::Object(slot) => {
                    is_obj[k] = 1.0;
                    feats[k * f..(k + 1) * f].copy_from_slice(&objects[bi][slot]);
                }
            }
        }
    }
    TokenBatch {
        word_ids: int2(ids, [b, l], device),
        is_object: float3(is_obj, [b, l, 1], device),
        is_word: float3(is_word, [b, l, 1], device),
        ref_feats: float3(feats, [b, l, f], device),
        pad: bool2(pad, [b, l], device),
        valid: float2(valid, [b, l], device),
        lens: tokens.iter().map(|t| t.len()).collect(),
    }
}

/// Object slots and proprio of a batch. The backbones read the objects as tokens padded only
/// to the most objects of any sample (`M'`): padded tokens are masked out of every attention,
/// so the real tokens' outputs do not depend on them, and leaving them out saves their compute.
/// The concept graph keeps all `cfg.max_objects` slots as nodes (its state has a fixed shape).
#[derive(Clone, Debug)]
pub struct SceneBatch {
    /// `[B, M', F]`
    pub obj_feats: Tensor<3>,
    /// True at empty slots. `[B, M']`
    pub obj_pad: Tensor<2, Bool>,
    /// True at empty slots, over all `cfg.max_objects` slots (graph nodes). `[B, M]`
    pub slot_pad: Tensor<2, Bool>,
    /// `[B, P]`
    pub proprio: Tensor<2>,
    /// Number of real objects per sample.
    pub n_objects: Vec<usize>,
    /// Flat copy of the features, `[B, M', F]` row-major (for edge geometry).
    pub feats_host: Vec<f32>,
}

/// Pads the scene part of a (validated) batch, object tokens to the batch's most objects.
pub fn scene_batch(cfg: &IstarConfig, batch: &[StepInput], device: &Device) -> SceneBatch {
    let most = batch.iter().map(|s| s.objects.len()).max().unwrap_or(0);
    scene_batch_padded(cfg, batch, most, device)
}

/// [`scene_batch`] with the object tokens padded to `tokens` (clamped to
/// `most objects..=cfg.max_objects`): `cfg.max_objects` gives the fixed-size layout that
/// [`scene_batch`] improves on (`cargo bench` compares the two).
pub fn scene_batch_padded(cfg: &IstarConfig, batch: &[StepInput], tokens: usize, device: &Device) -> SceneBatch {
    let (b, f, p) = (batch.len(), cfg.obj_feat_dim, cfg.proprio_dim);
    let most = batch.iter().map(|s| s.objects.len()).max().unwrap_or(0);
    let m = tokens.max(most).clamp(1, cfg.max_objects);
    let mut feats = vec![0f32; b * m * f];
    let mut pad = vec![true; b * m];
    let mut slot_pad = vec![true; b * cfg.max_objects];
    let mut prop = vec![0f32; b * p];
    for (bi, s) in batch.iter().enumerate() {
        for (oi, o) in s.objects.iter().enumerate() {
            let k = bi * m + oi;
            pad[k] = false;
            slot_pad[bi * cfg.max_objects + oi] = false;
            feats[k * f..(k + 1) * f].copy_from_slice(o);
        }
        prop[bi * p..(bi + 1) * p].copy_from_slice(&s.proprio);
    }
    SceneBatch {
        obj_feats: float3(feats.clone(), [b, m, f], device),
        obj_pad: bool2(pad, [b, m], device),
        slot_pad: bool2(slot_pad, [b, cfg.max_objects], device),
        proprio: float2(prop, [b, p], device),
        n_objects: batch.iter().map(|s| s.objects.len()).collect(),
        feats_host: feats,
    }
}
