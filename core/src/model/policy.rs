//! Action policy: a second backbone instance conditioned on prompt embeddings, a readout token,
//! and an action head (OFT-style chunk or VIMA-style primitive bins).

#[allow(unused_imports)]
use crate::prelude::*;
use burn::module::{Module, Param};
use burn::nn::transformer::{TransformerEncoder, TransformerEncoderInput};
use burn::nn::{Embedding, EmbeddingConfig, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Bool, Device, Tensor};

use super::encoder::{encoder_layers, segment_rows, Backbone, EMBED_INIT};
use super::tensors::{no_padding, SceneBatch};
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
                .map(|_| ResBlock { norm: LayerNormConfig::new(h).init(device), fc: LinearConfig::new(h, h).init(device) })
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

/// The pointer head's attention ([`HeadKind::Pointer`]): per pose, a query from the readout
/// against keys from the object tokens' final states; the offsets and headings come from a
/// [`PrimitiveHead`]-shaped MLP on the readout.
#[derive(Module, Debug)]
pub struct PointerHead {
    pub bins: PrimitiveHead,
    /// `[d] → [n_poses · d]`: one query per pose.
    pub query: Linear,
    /// `[d] → [d]`: the object tokens' keys.
    pub key: Linear,
}

/// What masks a padding token out of a pointer's softmax.
const POINTER_MASK: f32 = -1e9;

impl PointerHead {
    pub fn init(cfg: &IstarConfig, device: &Device) -> Self {
        let d = cfg.d_model;
        Self {
            bins: PrimitiveHead::init(cfg, device),
            query: LinearConfig::new(d, cfg.n_poses * d).init(device),
            key: LinearConfig::new(d, d).init(device),
        }
    }

    /// Pointer logits per pose over the object tokens: readout `[B, d]`, object states
    /// `[B, M, d]` with their padding `[B, M]` → `n_poses` tensors `[B, M]` (padding at
    /// [`POINTER_MASK`]).
    pub fn point(&self, readout: Tensor<2>, objects: Tensor<3>, pad: Tensor<2, Bool>) -> Vec<Tensor<2>> {
        let [b, m, d] = objects.dims();
        let p = self.query.weight.dims()[1] / d;
        let poses = self.query.forward(readout).reshape([b, p, d]); // [B, P, d]
        let keys = self.key.forward(objects); // [B, M, d]
        let logits = poses.matmul(keys.swap_dims(1, 2)).div_scalar((d as f32).sqrt()); // [B, P, M]
        let logits = logits.mask_fill(pad.unsqueeze_dim::<3>(1).expand([b, p, m]), POINTER_MASK);
        (0..p).map(|k| logits.clone().slice([0..b, k..k + 1, 0..m]).reshape([b, m])).collect()
    }
}

/// The configured action head (exactly one of the three is present).
#[derive(Module, Debug)]
pub struct ActionHead {
    pub chunk: Option<ChunkHead>,
    pub primitive: Option<PrimitiveHead>,
    pub pointer: Option<PointerHead>,
}

impl ActionHead {
    pub fn init(cfg: &IstarConfig, device: &Device) -> Self {
        let none = Self { chunk: None, primitive: None, pointer: None };
        match cfg.head {
            HeadKind::Chunk => Self { chunk: Some(ChunkHead::init(cfg, device)), ..none },
            HeadKind::Primitive => Self { primitive: Some(PrimitiveHead::init(cfg, device)), ..none },
            HeadKind::Pointer => Self { pointer: Some(PointerHead::init(cfg, device)), ..none },
        }
    }

    /// `[B, d]` → raw head output `[B, head_out]` (the pointer head's offsets and headings).
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        match (&self.chunk, &self.primitive, &self.pointer) {
            (Some(h), _, _) => h.forward(x),
            (None, Some(h), _) => h.forward(x),
            (None, None, Some(h)) => h.bins.forward(x),
            (None, None, None) => unreachable!("an action head is always configured"),
        }
    }
}

/// The action policy's own layers above a shared trunk ([`IstarConfig::shared_layers`]): they
/// read the conditioning tokens and the trunk's scene token states, with the readout token.
#[derive(Module, Debug)]
pub struct UpperLayers {
    /// Segment embeddings: 0 conditioning, 1 scene token states from the trunk.
    pub segment: Embedding,
    pub encoder: TransformerEncoder,
    pub norm: LayerNorm,
}

/// The action-generating backbone instance with its readout token: a whole backbone
/// (`shared_layers = 0`), or the layers above the trunk that it shares with the pre-action
/// module.
#[derive(Module, Debug)]
pub struct ActionPolicy {
    pub backbone: Option<Backbone>,
    pub upper: Option<UpperLayers>,
    /// Learned readout token appended last. `[1, d]`
    pub readout: Param<Tensor<2>>,
}

impl ActionPolicy {
    pub fn init(cfg: &IstarConfig, device: &Device) -> Self {
        let shared = cfg.shared_layers > 0;
        Self {
            backbone: (!shared).then(|| Backbone::init(cfg, device)),
            upper: shared.then(|| UpperLayers {
                segment: EmbeddingConfig::new(2, cfg.d_model).with_initializer(EMBED_INIT).init(device),
                encoder: encoder_layers(cfg, cfg.policy_layers(), device),
                norm: LayerNormConfig::new(cfg.d_model).init(device),
            }),
            readout: Initializer::Normal { mean: 0.0, std: 0.02 }.init([1, cfg.d_model], device),
        }
    }

    fn readout_token(&self, b: usize) -> Tensor<3> {
        let d = self.readout.dims()[1];
        self.readout.val().reshape([1, 1, d]).repeat_dim(0, b) // [B, 1, d]
    }

    /// `conditioning [B, L, d]` (goal ++ extra prompt tokens, `pad [B, L]`) + scene → readout
    /// `[B, d]`, through the whole backbone, and every token's final state `[B, L + M + 2, d]`
    /// (conditioning, objects, proprio, readout).
    pub fn forward(&self, conditioning: Tensor<3>, pad: Tensor<2, Bool>, scene: &SceneBatch) -> (Tensor<2>, Tensor<3>) {
        let backbone = self.backbone.as_ref().expect("a policy without a shared trunk has a whole backbone");
        let [b, _l, d] = conditioning.dims();
        let y = backbone.forward(conditioning, pad, scene, Some(self.readout_token(b))); // [B, T, d]
        let t = y.dims()[1];
        (y.clone().slice([0..b, t - 1..t, 0..d]).reshape([b, d]), y) // [B, d]
    }

    /// Above a shared trunk: `conditioning [B, L, d]` (`pad [B, L]`) and the trunk's scene token
    /// states `scene [B, M + 1, d]` (objects and proprio, `scene_pad [B, M + 1]`) → readout `[B, d]`,
    /// and every token's final state `[B, L + M + 2, d]` (conditioning, scene, readout).
    pub fn forward_upper(
        &self,
        conditioning: Tensor<3>,
        pad: Tensor<2, Bool>,
        scene: Tensor<3>,
        scene_pad: Tensor<2, Bool>,
    ) -> (Tensor<2>, Tensor<3>) {
        let upper = self.upper.as_ref().expect("a policy above a shared trunk has its upper layers");
        let [b, l, d] = conditioning.dims();
        let m = scene.dims()[1];
        let x = Tensor::cat(
            vec![
                conditioning + segment_rows(&upper.segment, 0, b, l),
                scene + segment_rows(&upper.segment, 1, b, m),
                self.readout_token(b),
            ],
            1,
        ); // [B, T, d]
        let pad = Tensor::cat(vec![pad, scene_pad, no_padding(b, 1, &x.device())], 1); // [B, T]
        let y = upper.norm.forward(upper.encoder.forward(TransformerEncoderInput::new(x).mask_pad(pad)));
        let t = y.dims()[1];
        (y.clone().slice([0..b, t - 1..t, 0..d]).reshape([b, d]), y) // [B, d]
    }
}
