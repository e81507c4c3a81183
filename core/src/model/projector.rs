//! Subtask prompt projector (paper §3.3): maps structure-aware concepts into the action policy's
//! prompt-embedding space as S subprompt tokens.

#[allow(unused_imports)]
use crate::prelude::*;
use burn::module::{Module, Param};
use burn::nn::{Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::gelu;
use burn::tensor::{Bool, Device, Tensor, TensorData};

use super::graph::MultiHeadAttention;
use super::{IstarConfig, ProjectorKind};

/// `Enc`: S learned queries cross-attend to the graph output in one pass.
/// `EncDec`: S autoregressive steps, each attending (causally) to the tokens so far and to the
/// graph output; teacher forcing in training.
#[derive(Module, Debug)]
pub struct SubpromptProjector {
    /// Learned subprompt queries (positions). `[S, d]`
    pub queries: Param<Tensor<2>>,
    pub norm_query: LayerNorm,
    pub cross: MultiHeadAttention,
    pub norm_ffn: LayerNorm,
    pub ffn_in: Linear,
    pub ffn_out: Linear,
    pub norm_out: LayerNorm,
    pub out: Linear,
    /// EncDec only: start token `[1, d]`, embedding of produced tokens, causal self-attention.
    pub bos: Option<Param<Tensor<2>>>,
    pub token_in: Option<Linear>,
    pub norm_self: Option<LayerNorm>,
    pub self_attn: Option<MultiHeadAttention>,
}

impl SubpromptProjector {
    pub fn init(cfg: &IstarConfig, device: &Device) -> Self {
        let (d, s) = (cfg.prompt_width(), cfg.subprompt_len);
        let normal = Initializer::Normal { mean: 0.0, std: 0.02 };
        let dec = cfg.projector == ProjectorKind::EncDec;
        Self {
            queries: normal.init([s, d], device),
            norm_query: LayerNormConfig::new(d).init(device),
            cross: MultiHeadAttention::init(d, cfg.graph_heads, device),
            norm_ffn: LayerNormConfig::new(d).init(device),
            ffn_in: LinearConfig::new(d, 2 * d).init(device),
            ffn_out: LinearConfig::new(2 * d, d).init(device),
            norm_out: LayerNormConfig::new(d).init(device),
            out: LinearConfig::new(d, d).init(device),
            bos: dec.then(|| normal.init([1, d], device)),
            token_in: dec.then(|| LinearConfig::new(d, d).init(device)),
            norm_self: dec.then(|| LayerNormConfig::new(d).init(device)),
            self_attn: dec.then(|| MultiHeadAttention::init(d, cfg.graph_heads, device)),
        }
    }

    /// Subprompt length S.
    pub fn len(&self) -> usize {
        self.queries.dims()[0]
    }

    /// Whether the subprompt has no tokens (never, for a configuration that validates).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Projects `memory [B, N, d]` (graph output or raw concepts; `memory_pad [B, N]`) to
    /// subprompt embeddings `[B, S, d]`. For `EncDec`, `teacher [B, S, d]` (target embeddings)
    /// enables teacher forcing; without it the S tokens are generated one by one.
    pub fn forward(&self, memory: Tensor<3>, memory_pad: Tensor<2, Bool>, teacher: Option<Tensor<3>>) -> Tensor<3> {
        let [b, _n, d] = memory.dims();
        let s = self.len();
        match (&self.bos, teacher) {
            (None, _) => self.block(memory, memory_pad, None, s), // [B, S, d]
            (Some(bos), Some(teacher)) => {
                let bos = bos.val().reshape([1, 1, d]).repeat_dim(0, b); // [B, 1, d]
                let prev = Tensor::cat(vec![bos, teacher.slice([0..b, 0..s - 1, 0..d])], 1);
                self.block(memory, memory_pad, Some(prev), s) // [B, S, d]
            }
            (Some(bos), None) => {
                let mut prev = bos.val().reshape([1, 1, d]).repeat_dim(0, b); // [B, 1, d]
                let mut outs = Vec::with_capacity(s);
                for step in 0..s {
                    let y = self.block(memory.clone(), memory_pad.clone(), Some(prev.clone()), step + 1);
                    let last = y.slice([0..b, step..step + 1, 0..d]); // [B, 1, d]
                    outs.push(last.clone());
                    prev = Tensor::cat(vec![prev, last], 1); // [B, step + 2, d]
                }
                Tensor::cat(outs, 1) // [B, S, d]
            }
        }
    }

    /// One pass over the first `len` positions; `prev [B, ≥len, d]` are the tokens fed back (EncDec).
    fn block(&self, memory: Tensor<3>, memory_pad: Tensor<2, Bool>, prev: Option<Tensor<3>>, len: usize) -> Tensor<3> {
        let [b, _n, d] = memory.dims();
        let device = memory.device();
        let q = self.queries.val().slice([0..len, 0..d]).reshape([1, len, d]).repeat_dim(0, b);
        let mut x = q; // [B, len, d]
        if let (Some(prev), Some(token_in), Some(norm), Some(attn)) = (prev, &self.token_in, &self.norm_self, &self.self_attn) {
            x = x + token_in.forward(prev.slice([0..b, 0..len, 0..d])); // [B, len, d]
            let mut causal = vec![false; b * len * len];
            for bi in 0..b {
                for i in 0..len {
                    for j in i + 1..len {
                        causal[(bi * len + i) * len + j] = true;
                    }
                }
            }
            let causal: Tensor<3, Bool> = Tensor::from_data(TensorData::new(causal, [b, len, len]), &device);
            let h = norm.forward(x.clone());
            x = x + attn.forward(h.clone(), h, None, Some(causal), None).0; // [B, len, d]
        }
        let h = self.norm_query.forward(x.clone());
        x = x + self.cross.forward(h, memory, Some(memory_pad), None, None).0; // [B, len, d]
        let h = self.norm_ffn.forward(x.clone());
        x = x + self.ffn_out.forward(gelu(self.ffn_in.forward(h))); // [B, len, d]
        self.out.forward(self.norm_out.forward(x)) // [B, len, d]
    }
}
