//! Action policy: a second backbone instance conditioned on prompt embeddings, a readout token,
//! and an action head (OFT-style chunk or VIMA-style primitive bins).

#[allow(unused_imports)]
use crate::prelude::*;
use burn::module::{Module, Param};
use burn::nn::{Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Bool, Device, Tensor};

use super::encoder::Backbone;
use super::tensors::SceneBatch;
use super::{HeadKind, IstarConfig};

/// Pre-LayerNorm residual block of the MLP-ResNet: `x + ReLU(W LN(x))`.
#[derive(Module, Debug)]
pub struct ResBlock {
    pub norm: LayerNorm,
    pub fc: Linear,
}

impl ResBlock {
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        x.clone() + relu(self.fc.forward(self.norm.forward(x)))
    }
}

/// OpenVLA-OFT L1 head: LN → Linear → ReLU → 2 pre-LN residual blocks → LN → Linear(K·A).
#[derive(Module, Debug)]
pub struct ChunkHead {
    pub norm_in: LayerNorm,
    pub fc_in: Linear,
    pub blocks: Vec<ResBlock>,
    pub norm_out: LayerNorm,
    pub fc_out: Linear,
}

impl ChunkHead {
    pub fn init(cfg: &IstarConfig, device: &Device) -> Self {
        let h = cfg.head_hidden;
        Self {
            norm_in: LayerNormConfig::new(cfg.d_model).init(device),
            fc_in: LinearConfig::new(cfg.d_model, h).init(device),
            blocks: (0..2)
                .map(|_| ResBlock {
                    norm: LayerNormConfig::new(h).init(device),
                    fc: LinearConfig::new(h, h).init(device),
                })
                .collect(),
            norm_out: LayerNormConfig::new(h).init(device),
            fc_out: LinearConfig::new(h, cfg.head_out()).init(device),
        }
    }

    /// `[B, d]` → `[B, K·A]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let mut x = relu(self.fc_in.forward(self.norm_in.forward(x))); // [B, hidden]
        for block in &self.blocks {
            x = block.forward(x); // [B, hidden]
        }
        self.fc_out.forward(self.norm_out.forward(x)) // [B, K·A]
    }
}

/// VIMA-style primitive head: MLP → logits for (x, y, rotation) bins of each pose.
#[derive(Module, Debug)]
pub struct PrimitiveHead {
    pub norm_in: LayerNorm,
    pub fc_in: Linear,
    pub fc_out: Linear,
}

impl PrimitiveHead {
    pub fn init(cfg: &IstarConfig, device: &Device) -> Self {
        Self {
            norm_in: LayerNormConfig::new(cfg.d_model).init(device),
            fc_in: LinearConfig::new(cfg.d_model, cfg.head_hidden).init(device),
            fc_out: LinearConfig::new(cfg.head_hidden, cfg.head_out()).init(device),
        }
    }

    /// `[B, d]` → `[B, poses·(x + y + rot)]` concatenated logits.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.fc_out.forward(relu(self.fc_in.forward(self.norm_in.forward(x))))
    }
}

/// The configured action head (exactly one of the two is present).
#[derive(Module, Debug)]
pub struct ActionHead {
    pub chunk: Option<ChunkHead>,
    pub primitive: Option<PrimitiveHead>,
}

impl ActionHead {
    pub fn init(cfg: &IstarConfig, device: &Device) -> Self {
        match cfg.head {
            HeadKind::Chunk => Self { chunk: Some(ChunkHead::init(cfg, device)), primitive: None },
            HeadKind::Primitive => {
                Self { chunk: None, primitive: Some(PrimitiveHead::init(cfg, device)) }
            }
        }
    }

    /// `[B, d]` → raw head output `[B, head_out]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        match (&self.chunk, &self.primitive) {
            (Some(h), _) => h.forward(x),
            (None, Some(h)) => h.forward(x),
            (None, None) => unreachable!("an action head is always configured"),
        }
    }
}

/// The action-generating backbone instance with its readout token.
#[derive(Module, Debug)]
pub struct ActionPolicy {
    pub backbone: Backbone,
    /// Learned readout token appended after the proprio token. `[1, d]`
    pub readout: Param<Tensor<2>>,
}

impl ActionPolicy {
    pub fn init(cfg: &IstarConfig, device: &Device) -> Self {
        Self {
            backbone: Backbone::init(cfg, device),
            readout: Initializer::Normal { mean: 0.0, std: 0.02 }.init([1, cfg.d_model], device),
        }
    }

    /// `conditioning [B, L, d]` (goal ++ extra prompt tokens, `pad [B, L]`) + scene → readout `[B, d]`.
    pub fn forward(
        &self,
        conditioning: Tensor<3>,
        pad: Tensor<2, Bool>,
        scene: &SceneBatch,
    ) -> Tensor<2> {
        let [b, _l, d] = conditioning.dims();
        let readout = self.readout.val().reshape([1, 1, d]).repeat_dim(0, b); // [B, 1, d]
        let y = self.backbone.forward(conditioning, pad, scene, Some(readout)); // [B, T, d]
        let t = y.dims()[1];
        y.slice([0..b, t - 1..t, 0..d]).reshape([b, d]) // [B, d]
    }
}
