//! Prompt encoder and the transformer backbone shared (as a family) by the pre-action module
//! and the action policy.

#[allow(unused_imports)]
use crate::prelude::*;
use burn::module::Module;
use burn::nn::transformer::{TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput};
use burn::nn::{Embedding, EmbeddingConfig, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::{Bool, Device, Int, Tensor};

use super::tensors::{no_padding, SceneBatch, TokenBatch};
use super::IstarConfig;

/// Initialisation of every embedding table (GPT-style N(0, 0.02)): burn's default N(0, 1)
/// swamps the linear projections of the object features in the residual stream.
pub const EMBED_INIT: Initializer = Initializer::Normal { mean: 0.0, std: 0.02 };

/// Embeds multimodal prompts: words by a lookup table, object references by a linear map of the
/// referenced slot's features, plus a learned positional embedding, in the prompt-embedding
/// space ([`IstarConfig::prompt_width`]). Also the target space of the subtask prompt projector.
#[derive(Module, Debug)]
pub struct PromptEncoder {
    pub word: Embedding,
    pub object: Linear,
    pub position: Embedding,
    /// Prompt space → `d_model`, when the prompt space is narrower: the backbones read goal,
    /// subtask list and subprompt tokens alike through it.
    pub lift: Option<Linear>,
}

impl PromptEncoder {
    pub fn init(cfg: &IstarConfig, device: &Device) -> Self {
        let p = cfg.prompt_width();
        Self {
            word: EmbeddingConfig::new(cfg.vocab_size, p).with_initializer(EMBED_INIT).init(device),
            object: LinearConfig::new(cfg.obj_feat_dim, p).init(device),
            position: EmbeddingConfig::new(cfg.max_prompt_len.max(cfg.subprompt_len), p).with_initializer(EMBED_INIT).init(device),
            lift: cfg.lifts_prompt().then(|| LinearConfig::new(p, cfg.d_model).init(device)),
        }
    }

    /// Prompt-space tokens `[B, L, p]` as a backbone reads them, `[B, L, d]`.
    pub fn lift(&self, x: Tensor<3>) -> Tensor<3> {
        match &self.lift {
            Some(lift) => lift.forward(x),
            None => x,
        }
    }

    /// Token embeddings with positions, zero at padding. Output `[B, L, p]`.
    pub fn forward(&self, tokens: &TokenBatch) -> Tensor<3> {
        let [b, l] = tokens.word_ids.dims();
        let x = self.content(tokens) + self.positions(b, l, &tokens.word_ids.device()); // [B, L, p]
        let p = x.dims()[2];
        let valid = tokens.valid.clone().reshape([b, l, 1]).repeat_dim(2, p);
        x * valid // [B, L, p]
    }

    /// What the tokens say, without their positions (words and object references), zero
    /// at padding: the space in which subprompts are predicted and read back. `[B, L, p]`.
    pub fn content(&self, tokens: &TokenBatch) -> Tensor<3> {
        let [b, l] = tokens.word_ids.dims();
        let words = self.word.forward(tokens.word_ids.clone()); // [B, L, p]
        let p = words.dims()[2];
        let objects = self.object.forward(tokens.ref_feats.clone()); // [B, L, p]
        let x = words * tokens.is_word.clone().repeat_dim(2, p) + objects * tokens.is_object.clone().repeat_dim(2, p); // [B, L, p]
        let valid = tokens.valid.clone().reshape([b, l, 1]).repeat_dim(2, p);
        x * valid
    }

    /// Learned position embeddings of positions `0..l`. `[B, l, p]`.
    pub fn positions(&self, b: usize, l: usize, device: &Device) -> Tensor<3> {
        let pos_ids = Tensor::<1, Int>::arange(0..l as i64, device).reshape([1, l]);
        self.position.forward(pos_ids).repeat_dim(0, b)
    }

    /// Mean of the real tokens' embeddings. Output `[B, p]`.
    pub fn mean_pooled(&self, tokens: &TokenBatch) -> Tensor<2> {
        masked_mean(self.forward(tokens), tokens.valid.clone())
    }
}

/// Mean over dim 1 of `x [B, L, d]` where `valid [B, L]` is 1. Output `[B, d]`.
pub fn masked_mean(x: Tensor<3>, valid: Tensor<2>) -> Tensor<2> {
    let [b, l, d] = x.dims();
    let w = valid.reshape([b, l, 1]);
    let n = w.clone().sum_dim(1).clamp_min(1.0).reshape([b, 1]); // [B, 1]
    let s = (x * w.repeat_dim(2, d)).sum_dim(1).reshape([b, d]); // [B, d]
    s / n.repeat_dim(1, d)
}

/// One backbone instance: a pre-LN transformer encoder over
/// `prompt ++ object tokens ++ proprio token ++ extra tokens`.
#[derive(Module, Debug)]
pub struct Backbone {
    pub object_in: Linear,
    pub proprio_in: Linear,
    /// Segment embeddings: 0 prompt, 1 object, 2 proprio, 3 extra.
    pub segment: Embedding,
    /// Slot identity of object tokens (graph node i is slot i at every step).
    pub slot: Embedding,
    pub encoder: TransformerEncoder,
    pub norm: LayerNorm,
}

impl Backbone {
    /// A whole instance of `cfg.n_layers` layers.
    pub fn init(cfg: &IstarConfig, device: &Device) -> Self {
        Self::init_layers(cfg, cfg.n_layers, device)
    }

    /// An instance of `layers` transformer layers (a shared trunk has fewer than `n_layers`).
    pub fn init_layers(cfg: &IstarConfig, layers: usize, device: &Device) -> Self {
        Self {
            object_in: LinearConfig::new(cfg.obj_feat_dim, cfg.d_model).init(device),
            proprio_in: LinearConfig::new(cfg.proprio_dim, cfg.d_model).init(device),
            segment: EmbeddingConfig::new(4, cfg.d_model).with_initializer(EMBED_INIT).init(device),
            slot: EmbeddingConfig::new(cfg.max_objects, cfg.d_model).with_initializer(EMBED_INIT).init(device),
            encoder: encoder_layers(cfg, layers, device),
            norm: LayerNormConfig::new(cfg.d_model).init(device),
        }
    }

    /// Runs the backbone. `prompt [B, L, d]` with `prompt_pad [B, L]` (true = padding), the scene,
    /// and `extra [B, E, d]` tokens appended last (always valid). Output `[B, L + M + 1 + E, d]`.
    pub fn forward(&self, prompt: Tensor<3>, prompt_pad: Tensor<2, Bool>, scene: &SceneBatch, extra: Option<Tensor<3>>) -> Tensor<3> {
        self.norm.forward(self.stream(prompt, prompt_pad, scene, extra)) // [B, T, d]
    }

    /// [`Backbone::forward`] without the final LayerNorm: the residual stream after the last
    /// layer, which the layers above a shared trunk continue. `[B, L + M + 1 + E, d]`.
    pub fn stream(&self, prompt: Tensor<3>, prompt_pad: Tensor<2, Bool>, scene: &SceneBatch, extra: Option<Tensor<3>>) -> Tensor<3> {
        let [b, l, _d] = prompt.dims();
        let [_, m, _f] = scene.obj_feats.dims();
        let device = prompt.device();
        let prompt = prompt + segment_rows(&self.segment, 0, b, l); // [B, L, d]
        let slot_ids = Tensor::<1, Int>::arange(0..m as i64, &device).reshape([1, m]);
        let objects = self.object_in.forward(scene.obj_feats.clone())
            + self.slot.forward(slot_ids).repeat_dim(0, b)
            + segment_rows(&self.segment, 1, b, m); // [B, M, d]
        let proprio = self.proprio_in.forward(scene.proprio.clone()).unsqueeze_dim::<3>(1) + segment_rows(&self.segment, 2, b, 1); // [B, 1, d]
        let mut parts = vec![prompt, objects, proprio];
        let mut pads = vec![prompt_pad, scene.obj_pad.clone(), no_padding(b, 1, &device)];
        if let Some(extra) = extra {
            let e = extra.dims()[1];
            parts.push(extra + segment_rows(&self.segment, 3, b, e)); // [B, E, d]
            pads.push(no_padding(b, e, &device));
        }
        let x = Tensor::cat(parts, 1); // [B, T, d]
        let pad = Tensor::cat(pads, 1); // [B, T]
        self.encoder.forward(TransformerEncoderInput::new(x).mask_pad(pad)) // [B, T, d]
    }
}

/// Row `i` of a segment embedding table, for `n` tokens of each of `b` samples. `[B, n, d]`
pub fn segment_rows(table: &Embedding, i: usize, b: usize, n: usize) -> Tensor<3> {
    let w = table.weight.val(); // [segments, d]
    let d = w.dims()[1];
    w.slice([i..i + 1, 0..d]).reshape([1, 1, d]).repeat_dim(0, b).repeat_dim(1, n)
}

/// `layers` pre-LN transformer encoder layers of the configured width.
pub fn encoder_layers(cfg: &IstarConfig, layers: usize, device: &Device) -> TransformerEncoder {
    TransformerEncoderConfig::new(cfg.d_model, cfg.d_ff, cfg.n_heads, layers).with_dropout(0.0).with_norm_first(true).init(device)
}
