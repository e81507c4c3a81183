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

/// The pairwise edge embeddings of eq. 6 in factored form. The edge MLP's last layer is linear,
/// so `E_ij = mask_ij (W2 g_ij + b2)` with `g_ij` its hidden layer: the attention applies `W2` to
/// `q_i` and to the attention-weighted `g`, never to every pair, and no `[B, N, N, d]` tensor is
/// built.
#[derive(Clone, Debug)]
pub struct EdgeTerms {
    /// `mask_ij g_ij`: the edge MLP's hidden layer per pair, zero where there is no edge. `[B, N, N, k]`
    pub hidden: Tensor<4>,
    /// 1 where an edge exists (between two object slots of the scene), else 0. `[B, N, N]`
    pub mask: Tensor<3>,
    /// `W2`. `[k, d]`
    pub weight: Tensor<2>,
    /// `b2`. `[d]`
    pub bias: Option<Tensor<1>>,
}

impl EdgeTerms {
    /// The edge embeddings themselves, `E_ij = mask_ij (W2 g_ij + b2)`. `[B, N, N, d]`
    pub fn embeddings(&self) -> Tensor<4> {
        let [b, n, _, k] = self.hidden.dims();
        let d = self.weight.dims()[1];
        let mut e = self.hidden.clone().reshape([b * n, n, k]).matmul(self.weight.clone().unsqueeze_dim::<3>(0)); // [B·N, N, d]
        if let Some(bias) = &self.bias {
            let mask = self.mask.clone().reshape([b * n, n, 1]);
            e = e + mask * bias.clone().reshape([1, 1, d]);
        }
        e.reshape([b, n, n, d])
    }
}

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
    /// `blocked [B, Nq, Nk]` are true where attention is forbidden; `edges` need Nq = Nk = N.
    /// Returns the output `[B, Nq, d]` and the weights `[B, H, Nq, Nk]`.
    pub fn forward(
        &self,
        queries: Tensor<3>,
        keys_values: Tensor<3>,
        key_pad: Option<Tensor<2, Bool>>,
        blocked: Option<Tensor<3, Bool>>,
        edges: Option<&EdgeTerms>,
    ) -> (Tensor<3>, Tensor<4>) {
        let [b, nq, d] = queries.dims();
        let nk = keys_values.dims()[1];
        let (h, dh) = (self.n_heads, d / self.n_heads);
        let q = self.heads(self.query.forward(queries)); // [B, H, Nq, dh]
        let k = self.heads(self.key.forward(keys_values.clone())); // [B, H, Nk, dh]
        let v = self.heads(self.value.forward(keys_values)); // [B, H, Nk, dh]
        let mut scores = q.clone().matmul(k.swap_dims(2, 3)); // [B, H, Nq, Nk]
                                                              // W2 per head, [1, H, k, dh], and the mask as [B, 1, N, N].
        let edge_heads = edges.map(|e| {
            let kk = e.weight.dims()[0];
            let w2 = e.weight.clone().reshape([1, kk, h, dh]).swap_dims(1, 2); // [1, H, k, dh]
            (e, w2, e.mask.clone().unsqueeze_dim::<4>(1))
        });
        if let Some((e, w2, mask)) = &edge_heads {
            // q_i·e_ij = (W2ᵀ q_i)·(mask_ij g_ij) + mask_ij (q_i·b2).
            let qw = q.clone().matmul(w2.clone().swap_dims(2, 3)); // [B, H, Nq, k]
            let pair = qw.swap_dims(1, 2).matmul(e.hidden.clone().swap_dims(2, 3)).swap_dims(1, 2); // [B, H, Nq, Nk]
            scores = scores + pair;
            if let Some(bias) = &e.bias {
                let qb = (q.clone() * bias.clone().reshape([1, h, 1, dh])).sum_dim(3); // [B, H, Nq, 1]
                scores = scores + mask.clone() * qb;
            }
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
        if let Some((e, w2, mask)) = edge_heads {
            // Σ_j a_ij e_ij = (Σ_j a_ij mask_ij g_ij) W2 + (Σ_j a_ij mask_ij) b2.
            let ag = weights.clone().swap_dims(1, 2).matmul(e.hidden.clone()).swap_dims(1, 2); // [B, H, Nq, k]
            out = out + ag.matmul(w2); // [B, H, Nq, dh]
            if let Some(bias) = &e.bias {
                let reach = (weights.clone() * mask).sum_dim(3); // [B, H, Nq, 1]
                out = out + reach * bias.clone().reshape([1, h, 1, dh]);
            }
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
        Self { input: LinearConfig::new(d_in, 3 * d_hidden).init(device), hidden: LinearConfig::new(d_hidden, 3 * d_hidden).init(device) }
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

/// Edge MLP over pairwise object geometry (relative position, distance) → `[B, N, N, d]` edge
/// embeddings, handed to the attention as [`EdgeTerms`].
#[derive(Module, Debug)]
pub struct EdgeMlp {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl EdgeMlp {
    pub fn init(hidden: usize, d: usize, device: &Device) -> Self {
        Self { fc1: LinearConfig::new(4, hidden).init(device), fc2: LinearConfig::new(hidden, d).init(device) }
    }

    /// The edge terms for the graph's N = M + 1 nodes: no edge between the action node or an
    /// empty slot and any node.
    pub fn forward(&self, scene: &SceneBatch, n_nodes: usize) -> EdgeTerms {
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
        let mask = float3(valid, [b, n, n], &device); // [B, N, N]
        let g = gelu(self.fc1.forward(geo)); // [B·N, N, k]
        let k = g.dims()[2];
        let hidden = g.reshape([b, n, n, k]) * mask.clone().unsqueeze_dim::<4>(3); // [B, N, N, k]
        EdgeTerms { hidden, mask, weight: self.fc2.weight.val(), bias: self.fc2.bias.as_ref().map(|p| p.val()) }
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
        let d = cfg.prompt_width();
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
    pub fn relational_reasoning(&self, fused: Tensor<3>, edges: Option<&EdgeTerms>, node_pad: Tensor<2, Bool>) -> (Tensor<3>, Tensor<4>) {
        self.attention.forward(fused.clone(), fused, Some(node_pad), None, edges)
    }

    /// One graph step over `nodes [B, N, d]` with the previous GRU hidden `h_prev [B, N, d]`.
    pub fn forward(&self, nodes: Tensor<3>, node_pad: Tensor<2, Bool>, h_prev: Tensor<3>, scene: &SceneBatch) -> GraphOutput {
        let n = nodes.dims()[1];
        let (gated, attr_gate) = self.attribute_gate(nodes); // [B, N, d]
                                                             // A missing object has no state: zero, as a node new to the batch starts.
        let valid = node_pad.clone().bool_not().float().unsqueeze_dim::<3>(2); // [B, N, 1]
        let hidden = self.dynamic_positional_encoding(h_prev, gated.clone()) * valid; // [B, N, d]
        let (pe_gated, order_gate) = self.order_gate(hidden.clone()); // [B, N, d]
        let fused = Self::fusion(gated.clone(), pe_gated); // [B, N, d]
        let edges = self.edges.as_ref().map(|mlp| mlp.forward(scene, n));
        let (attn, attention) = self.relational_reasoning(fused.clone(), edges.as_ref(), node_pad);
        let out = self.norm.forward(fused.clone() + attn); // [B, N, d]
        GraphOutput { attr_gate, gated, hidden, order_gate, fused, out, attention }
    }
}
