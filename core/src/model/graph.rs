//! Dynamic implicit concept graph (paper §3.2): attribute gate (eq. 2), dynamic positional
//! encoding (eq. 3), order gate (eq. 4), fusion (eq. 5), relational reasoning (eq. 6).

#[allow(unused_imports)]
use crate::prelude::*;
use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::{gelu, sigmoid, softmax};
use burn::tensor::{Bool, Device, Tensor};

use super::tensors::{float3, SceneBatch};
use super::IstarConfig;

/// Multi-head attention written out with tensor ops, with optional pairwise edge embeddings:
/// `score_ij = q_i·(k_j + e_ij)/√dh`, `out_i = Σ_j a_ij (v_j + e_ij)`.
#[derive(Module, Debug)]
pub struct MultiHeadAttention {
    pub query: Linear,
    pub key: Linear,
    pub value: Linear,
    pub output: Linear,
    #[module(skip)]
    pub n_heads: usize,
}

impl MultiHeadAttention {
    pub fn init(d: usize, n_heads: usize, device: &Device) -> Self {
        Self {
            query: LinearConfig::new(d, d).init(device),
            key: LinearConfig::new(d, d).init(device),
            value: LinearConfig::new(d, d).init(device),
            output: LinearConfig::new(d, d).init(device),
            n_heads,
        }
    }

    fn heads(&self, x: Tensor<3>) -> Tensor<4> {
        let [b, n, d] = x.dims();
        x.reshape([b, n, self.n_heads, d / self.n_heads]).swap_dims(1, 2) // [B, H, N, dh]
    }

    /// `queries [B, Nq, d]` attend to `keys_values [B, Nk, d]`. `key_pad [B, Nk]` and
    /// `blocked [B, Nq, Nk]` are true where attention is forbidden; `edges [B, Nq, Nk, d]`.
    /// Returns the output `[B, Nq, d]` and the weights `[B, H, Nq, Nk]`.
    pub fn forward(
        &self,
        queries: Tensor<3>,
        keys_values: Tensor<3>,
        key_pad: Option<Tensor<2, Bool>>,
        blocked: Option<Tensor<3, Bool>>,
        edges: Option<Tensor<4>>,
    ) -> (Tensor<3>, Tensor<4>) {
        let [b, nq, d] = queries.dims();
        let nk = keys_values.dims()[1];
        let (h, dh) = (self.n_heads, d / self.n_heads);
        let q = self.heads(self.query.forward(queries)); // [B, H, Nq, dh]
        let k = self.heads(self.key.forward(keys_values.clone())); // [B, H, Nk, dh]
        let v = self.heads(self.value.forward(keys_values)); // [B, H, Nk, dh]
        let mut scores = q.clone().matmul(k.swap_dims(2, 3)); // [B, H, Nq, Nk]
        let edges = edges.map(|e| {
            e.reshape([b, nq, nk, h, dh]).permute([0, 3, 1, 2, 4]) // [B, H, Nq, Nk, dh]
        });
        if let Some(e) = &edges {
            let q5 = q.unsqueeze_dim::<5>(3).repeat_dim(3, nk); // [B, H, Nq, Nk, dh]
            scores = scores + (q5 * e.clone()).sum_dim(4).reshape([b, h, nq, nk]);
        }
        let mut scores = scores.div_scalar((dh as f32).sqrt()); // [B, H, Nq, Nk]
        if let Some(pad) = key_pad {
            let mask = pad.reshape([b, 1, 1, nk]).repeat_dim(1, h).repeat_dim(2, nq);
            scores = scores.mask_fill(mask, -1.0e9);
        }
        if let Some(blocked) = blocked {
            let mask = blocked.reshape([b, 1, nq, nk]).repeat_dim(1, h);
            scores = scores.mask_fill(mask, -1.0e9);
        }
        let weights = softmax(scores, 3); // [B, H, Nq, Nk]
        let mut out = weights.clone().matmul(v); // [B, H, Nq, dh]
        if let Some(e) = edges {
            let w5 = weights.clone().unsqueeze_dim::<5>(4).repeat_dim(4, dh); // [B, H, Nq, Nk, dh]
            out = out + (w5 * e).sum_dim(3).reshape([b, h, nq, dh]);
        }
        let out = out.swap_dims(1, 2).reshape([b, nq, d]); // [B, Nq, d]
        (self.output.forward(out), weights)
    }
}

/// A single-step GRU cell (PyTorch gate convention) built from two linear maps.
#[derive(Module, Debug)]
pub struct GruCell {
    /// x → [r | z | n]
    pub input: Linear,
    /// h → [r | z | n]
    pub hidden: Linear,
}

impl GruCell {
    pub fn init(d_in: usize, d_hidden: usize, device: &Device) -> Self {
        Self {
            input: LinearConfig::new(d_in, 3 * d_hidden).init(device),
            hidden: LinearConfig::new(d_hidden, 3 * d_hidden).init(device),
        }
    }

    /// One step: `x [B, N, d_in]`, `h [B, N, d]` → new `h [B, N, d]`.
    pub fn forward(&self, x: Tensor<3>, h: Tensor<3>) -> Tensor<3> {
        let [b, n, d] = h.dims();
        let gx = self.input.forward(x); // [B, N, 3d]
        let gh = self.hidden.forward(h.clone()); // [B, N, 3d]
        let part = |t: &Tensor<3>, i: usize| t.clone().slice([0..b, 0..n, i * d..(i + 1) * d]);
        let r = sigmoid(part(&gx, 0) + part(&gh, 0)); // [B, N, d]
        let z = sigmoid(part(&gx, 1) + part(&gh, 1)); // [B, N, d]
        let c = (part(&gx, 2) + r * part(&gh, 2)).tanh(); // [B, N, d]
        let one_minus_z = z.clone().neg().add_scalar(1.0);
        one_minus_z * c + z * h // [B, N, d]
    }
}

/// Edge MLP over pairwise object geometry (relative position, distance) → `[B, N, N, d]`.
#[derive(Module, Debug)]
pub struct EdgeMlp {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl EdgeMlp {
    pub fn init(hidden: usize, d: usize, device: &Device) -> Self {
        Self {
            fc1: LinearConfig::new(4, hidden).init(device),
            fc2: LinearConfig::new(hidden, d).init(device),
        }
    }

    /// Edge embeddings for the graph's N = M + 1 nodes; zero for pairs with the action node or an
    /// empty slot. Output `[B, N, N, d]`.
    pub fn forward(&self, scene: &SceneBatch, n_nodes: usize) -> Tensor<4> {
        let [b, m, f] = scene.obj_feats.dims();
        let device = scene.obj_feats.device();
        let n = n_nodes;
        let mut geo = vec![0f32; b * n * n * 4];
        let mut valid = vec![0f32; b * n * n];
        for bi in 0..b {
            let no = scene.n_objects[bi].min(m);
            let pos = |o: usize| {
                let k = (bi * m + o) * f;
                [scene.feats_host[k], scene.feats_host[k + 1], scene.feats_host[k + 2]]
            };
            for i in 0..no {
                for j in 0..no {
                    let (pi, pj) = (pos(i), pos(j));
                    let rel = [pj[0] - pi[0], pj[1] - pi[1], pj[2] - pi[2]];
                    let dist = (rel[0] * rel[0] + rel[1] * rel[1] + rel[2] * rel[2]).sqrt();
                    let k = (bi * n + i) * n + j;
                    geo[k * 4..k * 4 + 4].copy_from_slice(&[rel[0], rel[1], rel[2], dist]);
                    valid[k] = 1.0;
                }
            }
        }
        let geo = float3(geo, [b * n, n, 4], &device); // [B·N, N, 4]
        let valid = float3(valid, [b * n, n, 1], &device); // [B·N, N, 1]
        let e = self.fc2.forward(gelu(self.fc1.forward(geo))); // [B·N, N, d]
        let d = e.dims()[2];
        (e * valid.repeat_dim(2, d)).reshape([b, n, n, d]) // [B, N, N, d]
    }
}

/// Everything the graph computes at one step.
#[derive(Clone, Debug)]
pub struct GraphOutput {
    /// σ(W_attr v). `[B, N, d]`
    pub attr_gate: Tensor<3>,
    /// ṽ (eq. 2). `[B, N, d]`
    pub gated: Tensor<3>,
    /// New GRU hidden h_t = v_pe (eq. 3). `[B, N, d]`
    pub hidden: Tensor<3>,
    /// σ(W_order v_pe). `[B, N, d]`
    pub order_gate: Tensor<3>,
    /// v_fused (eq. 5). `[B, N, d]`
    pub fused: Tensor<3>,
    /// V_out: LayerNorm(v_fused + Attn(...)) (eq. 6 with a residual). `[B, N, d]`
    pub out: Tensor<3>,
    /// Attention weights of eq. 6. `[B, H, N, N]`
    pub attention: Tensor<4>,
}

/// The dynamic implicit concept graph module.
#[derive(Module, Debug)]
pub struct ConceptGraph {
    pub w_attr: Linear,
    pub gru: GruCell,
    pub w_order: Linear,
    pub attention: MultiHeadAttention,
    pub edges: Option<EdgeMlp>,
    pub norm: LayerNorm,
}

impl ConceptGraph {
    pub fn init(cfg: &IstarConfig, device: &Device) -> Self {
        let d = cfg.d_model;
        Self {
            w_attr: LinearConfig::new(d, d).init(device),
            gru: GruCell::init(d, d, device),
            w_order: LinearConfig::new(d, d).init(device),
            attention: MultiHeadAttention::init(d, cfg.graph_heads, device),
            edges: cfg.use_edges.then(|| EdgeMlp::init(cfg.edge_hidden, d, device)),
            norm: LayerNormConfig::new(d).init(device),
        }
    }

    /// Attribute gate (eq. 2): ṽ = v ⊙ σ(W_attr v). Returns (ṽ, gate).
    pub fn attribute_gate(&self, v: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
        let gate = sigmoid(self.w_attr.forward(v.clone())); // [B, N, d]
        (v * gate.clone(), gate)
    }

    /// Dynamic positional encoding (eq. 3): h_{t,i}, v_pe = GRU(h_{t-1,i}, ṽ_i); v_pe = h_{t,i}.
    pub fn dynamic_positional_encoding(&self, h_prev: Tensor<3>, gated: Tensor<3>) -> Tensor<3> {
        self.gru.forward(gated, h_prev) // [B, N, d]
    }

    /// Order gate (eq. 4): v̂_pe = v_pe ⊙ σ(W_order v_pe). Returns (v̂_pe, gate).
    pub fn order_gate(&self, v_pe: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
        let gate = sigmoid(self.w_order.forward(v_pe.clone())); // [B, N, d]
        (v_pe * gate.clone(), gate)
    }

    /// Fusion (eq. 5): v_fused = ṽ + v̂_pe.
    pub fn fusion(gated: Tensor<3>, pe_gated: Tensor<3>) -> Tensor<3> {
        gated + pe_gated
    }

    /// Relational reasoning (eq. 6): Attn(Q = V_fused, K = V_fused + E, V = V_fused + E), masked
    /// slots excluded. Returns (attention output `[B, N, d]`, weights `[B, H, N, N]`).
    pub fn relational_reasoning(
        &self,
        fused: Tensor<3>,
        edges: Option<Tensor<4>>,
        node_pad: Tensor<2, Bool>,
    ) -> (Tensor<3>, Tensor<4>) {
        self.attention.forward(fused.clone(), fused, Some(node_pad), None, edges)
    }

    /// One graph step over `nodes [B, N, d]` with the previous GRU hidden `h_prev [B, N, d]`.
    pub fn forward(
        &self,
        nodes: Tensor<3>,
        node_pad: Tensor<2, Bool>,
        h_prev: Tensor<3>,
        scene: &SceneBatch,
    ) -> GraphOutput {
        let n = nodes.dims()[1];
        let (gated, attr_gate) = self.attribute_gate(nodes); // [B, N, d]
        let hidden = self.dynamic_positional_encoding(h_prev, gated.clone()); // [B, N, d]
        let (pe_gated, order_gate) = self.order_gate(hidden.clone()); // [B, N, d]
        let fused = Self::fusion(gated.clone(), pe_gated); // [B, N, d]
        let edges = self.edges.as_ref().map(|mlp| mlp.forward(scene, n)); // [B, N, N, d]
        let (attn, attention) = self.relational_reasoning(fused.clone(), edges, node_pad);
        let out = self.norm.forward(fused.clone() + attn); // [B, N, d]
        GraphOutput { attr_gate, gated, hidden, order_gate, fused, out, attention }
    }
}
