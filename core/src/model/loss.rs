//! Losses: structure loss (eq. 7), subprompt alignment, action losses.

#[allow(unused_imports)]
use crate::prelude::*;
use burn::tensor::activation::log_softmax;
use burn::tensor::{Bool, Int, Tensor};

/// Supervision of one sample's action.
#[derive(Clone, Debug, PartialEq)]
pub enum ActionTarget {
    /// K × action_dim continuous actions, row-major (`chunk_len * action_dim` values).
    Chunk(Vec<f32>),
    /// Bin indices `[x, y, rot]` per pose (`n_poses * 3` values).
    Bins(Vec<u32>),
}

/// Training supervision of one sample.
#[derive(Clone, Debug, PartialEq)]
pub struct StepTarget {
    pub action: ActionTarget,
    /// The true subprompt (≤ S tokens); needed by methods with a projector.
    pub subprompt: Option<Vec<super::PromptToken>>,
    /// Index of the graph node the subtask is about (`0..n_objects` or `cfg.max_objects` for the
    /// action node); needed by methods with the graph (alignment term).
    pub node: Option<usize>,
}

/// Weighted losses of one step. Absent terms are `None`.
#[derive(Clone, Debug)]
pub struct Losses {
    /// `w_action·action + w_structure·structure + w_subprompt·subprompt`. `[1]`
    pub total: Tensor<1>,
    pub action: Tensor<1>,
    pub structure: Option<Tensor<1>>,
    pub subprompt: Option<Tensor<1>>,
}

impl Losses {
    /// Scalar values `(total, action, structure, subprompt)`.
    pub fn values(&self) -> (f32, f32, Option<f32>, Option<f32>) {
        let v = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
        (v(&self.total), v(&self.action), self.structure.as_ref().map(v), self.subprompt.as_ref().map(v))
    }
}

/// Cosine similarity along the last dim: `a, b [B, N, d]` → `[B, N]`. A zero vector (an empty
/// graph slot) has similarity 0 and gradient 0: the squared norms are clamped before the square
/// root, whose derivative is infinite at 0.
pub fn cosine3(a: Tensor<3>, b: Tensor<3>) -> Tensor<2> {
    let [bs, n, _d] = a.dims();
    let dot = (a.clone() * b.clone()).sum_dim(2);
    let na = a.square().sum_dim(2).clamp_min(1e-16).sqrt();
    let nb = b.square().sum_dim(2).clamp_min(1e-16).sqrt();
    (dot / (na * nb).clamp_min(1e-8)).reshape([bs, n])
}

/// Mean Bernoulli entropy of gate values `g [B, N, d]` over the valid nodes (`node_valid [B, N]`).
pub fn order_gate_entropy(gate: Tensor<3>, node_valid: Tensor<2>) -> Tensor<1> {
    let [b, n, d] = gate.dims();
    let g = gate.clamp(1e-6, 1.0 - 1e-6);
    let one_minus = g.clone().neg().add_scalar(1.0);
    let h = (g.clone() * g.log() + one_minus.clone() * one_minus.log()).neg(); // [B, N, d]
    let w = node_valid.reshape([b, n, 1]).repeat_dim(2, d); // [B, N, d]
    let count = w.clone().sum().clamp_min(1.0);
    (h * w).sum() / count
}

/// Structure loss (eq. 7): L = −log softmax_j sim(ṽ_j, p_t) at node i − λ·H(σ(W_order v_pe)),
/// sim = cosine / τ; `align = false` drops the first term (w/o Concept Alignment).
#[allow(clippy::too_many_arguments)]
pub fn structure_loss(
    gated: Tensor<3>,
    node_pad: Tensor<2, Bool>,
    order_gate: Tensor<3>,
    subtask: Tensor<2>,
    target_node: Tensor<2, Int>,
    temperature: f64,
    lambda: f64,
    align: bool,
) -> Tensor<1> {
    let [b, n, d] = gated.dims();
    let node_valid = node_pad.clone().bool_not().float(); // [B, N]
    let entropy = order_gate_entropy(order_gate, node_valid); // [1]
    let regulariser = entropy.mul_scalar(-lambda);
    if !align {
        return regulariser;
    }
    let p = subtask.reshape([b, 1, d]).repeat_dim(1, n); // [B, N, d]
    let sim = cosine3(gated, p).div_scalar(temperature); // [B, N]
    let sim = sim.mask_fill(node_pad, -1.0e9); // [B, N]
    let logp = log_softmax(sim, 1); // [B, N]
    let nll = logp.gather(1, target_node).neg().mean(); // [1]
    nll + regulariser
}

/// Subprompt loss: mean over unmasked tokens of `1 − cos(pred, target)`.
/// `pred, target [B, S, d]`, `mask [B, S]` (1 = real target token).
pub fn subprompt_loss(pred: Tensor<3>, target: Tensor<3>, mask: Tensor<2>) -> Tensor<1> {
    let cos = cosine3(pred, target); // [B, S]
    let count = mask.clone().sum().clamp_min(1.0);
    (cos.neg().add_scalar(1.0) * mask).sum() / count
}

/// Pad target of the subprompt tokens past the true subprompt: their mean squared value, so
/// that the policy, which reads all S tokens, sees (near) zero where nothing was supervised.
/// `pred [B, S, d]`, `mask [B, S]` (1 = real target token). 0 when no token is padding.
pub fn pad_target_loss(pred: Tensor<3>, mask: Tensor<2>) -> Tensor<1> {
    let [b, s, d] = pred.dims();
    let pad = mask.neg().add_scalar(1.0); // [B, S]
    let count = pad.clone().sum().clamp_min(1.0);
    let sq = pred.powi_scalar(2).sum_dim(2).reshape([b, s]).div_scalar(d as f32); // [B, S]
    (sq * pad).sum() / count
}

/// L1 action-chunk loss (OpenVLA-OFT): mean |pred − target|, each action dimension weighted by
/// `weight [1, 1, A]` where given. `[B, K, A]`.
pub fn chunk_l1_loss(pred: Tensor<3>, target: Tensor<3>, weight: Option<Tensor<3>>) -> Tensor<1> {
    let err = (pred - target).abs(); // [B, K, A]
    match weight {
        Some(w) => {
            let dims = err.dims();
            (err * w.expand(dims)).mean()
        }
        None => err.mean(),
    }
}

/// A bin target smoothed by a Gaussian of `sigma` bins around `bin`, over `bins` bins
/// (`circular`: the distance wraps around, as headings do); sums to 1. `sigma` 0 is one-hot.
pub fn smoothed_bin_target(bins: usize, bin: usize, sigma: f32, circular: bool) -> Vec<f32> {
    if sigma <= 0.0 {
        return (0..bins).map(|j| if j == bin { 1.0 } else { 0.0 }).collect();
    }
    let w: Vec<f32> = (0..bins)
        .map(|j| {
            let d = j.abs_diff(bin);
            let d = if circular { d.min(bins - d) } else { d } as f32;
            libm::expf(-0.5 * (d / sigma) * (d / sigma))
        })
        .collect();
    let sum: f32 = w.iter().sum();
    w.into_iter().map(|x| x / sum).collect()
}

/// Cross-entropy of the primitive bins against smoothed targets: mean over components of the
/// batch-mean `-Σ q log p`. `logits[c] [B, bins_c]`, `targets[c] [B, bins_c]` (rows sum to 1).
pub fn bins_soft_cross_entropy(logits: &[Tensor<2>], targets: &[Tensor<2>]) -> Tensor<1> {
    let c = logits.len();
    let mut total: Option<Tensor<1>> = None;
    for (l, q) in logits.iter().zip(targets) {
        let b = l.dims()[0];
        let ce = (log_softmax(l.clone(), 1) * q.clone()).sum().neg().div_scalar(b as f32); // [1]
        total = Some(match total {
            Some(t) => t + ce,
            None => ce,
        });
    }
    total.expect("at least one bin component").div_scalar(c as f32)
}

/// Cross-entropy of the primitive bins (VIMA): mean over components of the batch-mean CE.
/// `logits[c] [B, bins_c]`, `targets [B, C]`.
pub fn bins_cross_entropy(logits: &[Tensor<2>], targets: Tensor<2, Int>) -> Tensor<1> {
    let [b, c] = targets.dims();
    let mut total: Option<Tensor<1>> = None;
    for (k, l) in logits.iter().enumerate() {
        let idx = targets.clone().slice([0..b, k..k + 1]); // [B, 1]
        let ce = log_softmax(l.clone(), 1).gather(1, idx).neg().mean(); // [1]
        total = Some(match total {
            Some(t) => t + ce,
            None => ce,
        });
    }
    total.expect("at least one bin component").div_scalar(c as f32)
}
