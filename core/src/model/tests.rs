//! Fast tests on a tiny config with the Flex backend.

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor};
use std::eprintln;

use super::graph::{ConceptGraph, MultiHeadAttention};
use super::loss::order_gate_entropy;
use super::tensors::{scene_batch, to_vec};
use super::*;

fn device() -> Device {
    Device::flex().autodiff()
}

/// Deterministic pseudo-random numbers in [-1, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
    fn vec(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.next()).collect()
    }
}

fn sample(cfg: &IstarConfig, rng: &mut Lcg, n_obj: usize, prompt: Vec<PromptToken>) -> StepInput {
    StepInput { prompt, objects: (0..n_obj).map(|_| rng.vec(cfg.obj_feat_dim)).collect(), proprio: rng.vec(cfg.proprio_dim) }
}

/// The tiny configuration of a method in each layout it has: two whole instances and, for the
/// pre-action methods, a trunk shared with the action policy (whose upper layers read the
/// goal's trunk states or not); each with the prompt space at the backbone's width and at half
/// of it.
fn layouts(method: Method) -> Vec<IstarConfig> {
    let mut v = vec![IstarConfig::tiny(method)];
    if method.has_pre_action() {
        v.push(IstarConfig::tiny(method).with_n_layers(2).with_shared_layers(1));
        v.push(IstarConfig::tiny(method).with_n_layers(2).with_shared_layers(1).with_trunk_goal(true));
    }
    let narrow: Vec<IstarConfig> = v.iter().map(|c| c.clone().with_prompt_dim(c.d_model / 2)).collect();
    v.extend(narrow);
    v
}

fn toy_batch(cfg: &IstarConfig) -> Vec<StepInput> {
    let mut rng = Lcg(7);
    vec![
        sample(cfg, &mut rng, 3, vec![PromptToken::Word(1), PromptToken::Object(0), PromptToken::Word(2)]),
        sample(cfg, &mut rng, 2, vec![PromptToken::Word(3), PromptToken::Object(1)]),
    ]
}

fn toy_targets(cfg: &IstarConfig, n: usize) -> Vec<StepTarget> {
    let mut rng = Lcg(11);
    (0..n)
        .map(|i| StepTarget {
            action: ActionTarget::Chunk(rng.vec(cfg.chunk_len * cfg.action_dim)),
            subprompt: Some(vec![PromptToken::Word(4 + i as u32), PromptToken::Object(0)]),
            node: Some(i % 2),
        })
        .collect()
}

#[test]
fn gates_lie_in_unit_interval_and_scale_their_input() {
    let cfg = IstarConfig::tiny(Method::Istar);
    let model = IstarModel::init(&cfg, &device()).unwrap();
    let batch = toy_batch(&cfg);
    let out = model.step(&batch, None, StepExtras::default()).unwrap();
    let g = out.graph.expect("istar has a graph");
    for gate in [to_vec(g.attr_gate.clone()), to_vec(g.order_gate.clone())] {
        assert!(gate.iter().all(|&x| x > 0.0 && x < 1.0), "gate outside (0, 1)");
    }
    let v = to_vec(out.nodes.unwrap());
    let vt = to_vec(g.gated);
    let ga = to_vec(g.attr_gate);
    for i in 0..v.len() {
        assert!((vt[i] - v[i] * ga[i]).abs() < 1e-5, "ṽ ≠ v ⊙ g");
        assert!(vt[i].abs() <= v[i].abs() + 1e-6, "|ṽ| > |v|");
    }
}

#[test]
fn carried_gru_state_changes_the_fused_nodes() {
    let cfg = IstarConfig::tiny(Method::Istar);
    let dev = device();
    let model = IstarModel::init(&cfg, &dev).unwrap();
    let batch = toy_batch(&cfg);
    let first = model.step(&batch, None, StepExtras::default()).unwrap();
    let fresh = model.step(&batch, None, StepExtras::default()).unwrap();
    let mut state = first.state.clone().unwrap();
    // Same a_{t-1} as the fresh call, different GRU hidden: only eq. 3's state differs.
    state.action = Tensor::zeros([batch.len(), cfg.d_model], &dev);
    let carried = model.step(&batch, Some(state), StepExtras::default()).unwrap();
    let a = to_vec(fresh.graph.unwrap().fused);
    let b = to_vec(carried.graph.unwrap().fused);
    let diff: f32 = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum();
    assert!(diff > 1e-3, "GRU state has no effect (diff {diff})");
    // And the state's action concept feeds eq. 1.
    let with_action = model.step(&batch, first.state, StepExtras::default()).unwrap();
    let c = to_vec(with_action.nodes.unwrap());
    let f = to_vec(fresh.nodes.unwrap());
    assert!(c.iter().zip(&f).map(|(x, y)| (x - y).abs()).sum::<f32>() > 1e-3);
}

#[test]
fn the_graph_state_follows_objects_that_come_and_go() {
    // The nodes are the step's object tokens and the action node; an object new to the scene
    // starts from h = 0, the others keep their GRU state, and the action node stays last.
    let dev = Device::flex();
    let h = Tensor::<3>::from_data(burn::tensor::TensorData::new((1..=8).map(|v| v as f32).collect::<Vec<_>>(), [1, 4, 2]), &dev);
    assert_eq!(to_vec(super::method::fit_nodes(h.clone(), 5)), vec![1., 2., 3., 4., 5., 6., 0., 0., 7., 8.]);
    assert_eq!(to_vec(super::method::fit_nodes(h.clone(), 2)), vec![1., 2., 7., 8.]);
    assert_eq!(to_vec(super::method::fit_nodes(h, 1)), vec![7., 8.]);
    let cfg = IstarConfig::tiny(Method::Istar);
    let model = IstarModel::init(&cfg, &dev).unwrap();
    let mut batch = toy_batch(&cfg);
    let three = model.step(&batch[..1], None, StepExtras::default()).unwrap();
    assert_eq!(three.state.as_ref().unwrap().hidden.as_ref().unwrap().dims(), [1, 4, cfg.d_model]);
    batch[0].objects.pop(); // one object leaves the view...
    let two = model.step(&batch[..1], three.state, StepExtras::default()).unwrap();
    assert_eq!(two.state.as_ref().unwrap().hidden.as_ref().unwrap().dims(), [1, 3, cfg.d_model]);
    batch[0].objects.push(vec![0.5; cfg.obj_feat_dim]); // ...and one comes back
    let back = model.step(&batch[..1], two.state, StepExtras::default()).unwrap();
    assert_eq!(back.graph.unwrap().hidden.dims(), [1, 4, cfg.d_model]);
}

fn entropy_after_training(lambda: f64) -> f32 {
    let cfg = IstarConfig::tiny(Method::Istar).with_lambda_entropy(lambda).with_w_structure(1.0);
    let dev = device();
    let mut model = IstarModel::init_seeded(&cfg, &dev, 3).unwrap();
    // Start from a committed order gate (σ(3) ≈ 0.95, entropy ≈ 0.2 nats) so both directions show.
    let graph = model.graph.as_mut().unwrap();
    graph.w_order.bias = Some(burn::module::Param::from_tensor(Tensor::full([cfg.d_model], 3.0, &dev)));
    let batch = toy_batch(&cfg);
    let targets = toy_targets(&cfg, batch.len());
    let mut optim = AdamConfig::new().init();
    for _ in 0..15 {
        let (_, losses) = model.forward_train(&batch, None, None, &targets).unwrap();
        let grads = GradientsParams::from_grads(losses.total.backward(), &model);
        model = optim.step(1e-2, model, grads);
    }
    let out = model.step(&batch, None, StepExtras::default()).unwrap();
    let valid = out.node_pad.unwrap().bool_not().float();
    order_gate_entropy(out.graph.unwrap().order_gate, valid).into_scalar::<f32>()
}

/// eq. 7 on one forward pass: w/o Concept Alignment keeps only the entropy regulariser
/// (−λ·H of the order gate), w/o Entropy only the alignment's negative log-likelihood, and the
/// full loss is their sum.
#[test]
fn no_align_and_no_entropy_each_drop_their_term_of_the_structure_loss() {
    let lambda = 0.5;
    let cfg = IstarConfig::tiny(Method::Istar).with_lambda_entropy(lambda).with_w_structure(1.0);
    let dev = device();
    let model = IstarModel::init(&cfg, &dev).unwrap();
    let batch = toy_batch(&cfg);
    let targets = toy_targets(&cfg, batch.len());
    let structure = |method: Method| {
        let mut m = model.clone();
        m.cfg.method = method;
        let (_, losses) = m.forward_train(&batch, None, None, &targets).unwrap();
        losses.structure.expect("a graph method has a structure loss").into_scalar::<f32>()
    };
    let (full, no_align, no_entropy) = (structure(Method::Istar), structure(Method::NoAlign), structure(Method::NoEntropy));
    let out = model.step(&batch, None, StepExtras::default()).unwrap();
    let valid = out.node_pad.unwrap().bool_not().float();
    let h = order_gate_entropy(out.graph.unwrap().order_gate, valid).into_scalar::<f32>();
    assert!(h > 0.01, "the order gate's entropy is measurable: {h}");
    assert!((no_align + lambda as f32 * h).abs() < 1e-5, "w/o alignment: −λ·H = {}, got {no_align}", -lambda as f32 * h);
    assert!(no_entropy > 0.0, "w/o entropy: the alignment NLL alone, got {no_entropy}");
    assert!((full - (no_align + no_entropy)).abs() < 1e-5, "full {full} = {no_align} + {no_entropy}");
}

#[test]
fn entropy_term_raises_order_gate_entropy() {
    let with = entropy_after_training(10.0);
    let without = entropy_after_training(0.0);
    eprintln!("order-gate entropy: λ=10 → {with}, λ=0 → {without}");
    assert!(with > without + 0.05, "entropy with λ: {with}, without: {without}");
}

/// A tiny concept graph over random nodes for every slot of the toy batch (3 and 2 objects),
/// with the edge terms of its scene: (config, graph, nodes, node padding, edges).
fn graph_on_toy_scene() -> (IstarConfig, ConceptGraph, Tensor<3>, Tensor<2, burn::tensor::Bool>, super::graph::EdgeTerms) {
    let cfg = IstarConfig::tiny(Method::Istar);
    let dev = device();
    let graph = ConceptGraph::init(&cfg, &dev);
    let scene = scene_batch(&cfg, &toy_batch(&cfg), &dev);
    let n = cfg.n_nodes();
    let nodes = Tensor::<3>::random([2, n, cfg.d_model], burn::tensor::Distribution::Normal(0.0, 1.0), &dev);
    let act_pad = Tensor::<2, burn::tensor::Bool>::from_data(burn::tensor::TensorData::new(vec![false; 2], [2, 1]), &dev);
    let pad = Tensor::cat(vec![scene.slot_pad.clone(), act_pad], 1);
    let edges = graph.edges.as_ref().unwrap().forward(&scene, n);
    (cfg, graph, nodes, pad, edges)
}

#[test]
fn edge_embeddings_change_attention() {
    let (cfg, graph, nodes, pad, edges) = graph_on_toy_scene();
    let n = cfg.n_nodes();
    let (with, w_with) = graph.relational_reasoning(nodes.clone(), Some(&edges), pad.clone());
    let (without, w_without) = graph.relational_reasoning(nodes, None, pad);
    let d1: f32 = to_vec(with).iter().zip(to_vec(without)).map(|(a, b)| (a - b).abs()).sum();
    let d2: f32 = to_vec(w_with.clone()).iter().zip(to_vec(w_without)).map(|(a, b)| (a - b).abs()).sum();
    assert!(d1 > 1e-3 && d2 > 1e-4, "edges had no effect ({d1}, {d2})");
    // Padded slots get no attention.
    let w = to_vec(w_with); // [B, H, N, N]; sample 1 has 2 objects: slots 2, 3 empty
    let (h, nn) = (cfg.graph_heads, n);
    for hi in 0..h {
        for i in 0..nn {
            for j in 2..cfg.max_objects {
                assert!(w[((h + hi) * nn + i) * nn + j] < 1e-6);
            }
        }
    }
}

/// Eq. 6 with the edge embeddings built for every pair, as written:
/// `score_ij = q_i·(k_j + e_ij)/√dh`, `out_i = Σ_j a_ij (v_j + e_ij)`.
fn dense_edge_attention(
    attn: &MultiHeadAttention,
    x: Tensor<3>,
    e: Tensor<4>,
    pad: Tensor<2, burn::tensor::Bool>,
) -> (Tensor<3>, Tensor<4>) {
    let [b, n, d] = x.dims();
    let (h, dh) = (attn.n_heads, d / attn.n_heads);
    let heads = |t: Tensor<3>| t.reshape([b, n, h, dh]).swap_dims(1, 2);
    let q = heads(attn.query.forward(x.clone()));
    let k = heads(attn.key.forward(x.clone()));
    let v = heads(attn.value.forward(x));
    let e = e.reshape([b, n, n, h, dh]).permute([0, 3, 1, 2, 4]); // [B, H, N, N, dh]
    let q5 = q.clone().unsqueeze_dim::<5>(3).repeat_dim(3, n);
    let scores = q.matmul(k.swap_dims(2, 3)) + (q5 * e.clone()).sum_dim(4).reshape([b, h, n, n]);
    let mask = pad.reshape([b, 1, 1, n]).repeat_dim(1, h).repeat_dim(2, n);
    let w = burn::tensor::activation::softmax(scores.div_scalar((dh as f32).sqrt()).mask_fill(mask, -1.0e9), 3);
    let w5 = w.clone().unsqueeze_dim::<5>(4).repeat_dim(4, dh);
    let out = w.clone().matmul(v) + (w5 * e).sum_dim(3).reshape([b, h, n, dh]);
    (attn.output.forward(out.swap_dims(1, 2).reshape([b, n, d])), w)
}

#[test]
fn factored_edge_attention_equals_eq_6_with_every_edge_embedding_built() {
    let (_, graph, nodes, pad, edges) = graph_on_toy_scene();
    let (out, w) = graph.relational_reasoning(nodes.clone(), Some(&edges), pad.clone());
    let (out_ref, w_ref) = dense_edge_attention(&graph.attention, nodes, edges.embeddings(), pad);
    let e = to_vec(edges.embeddings());
    assert!(e.iter().any(|v| v.abs() > 1e-3), "the edge embeddings are not all zero");
    for (what, a, r) in [("output", to_vec(out), to_vec(out_ref)), ("weights", to_vec(w), to_vec(w_ref))] {
        let worst = a.iter().zip(&r).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "{what} differ by {worst}");
    }
}

#[test]
fn a_configuration_written_before_a_field_existed_reads_as_the_model_it_was() {
    let cfg = IstarConfig::small(Method::Istar).with_shared_layers(2);
    let json = serde_json::to_string(&cfg).unwrap();
    assert_eq!(IstarConfig::from_json(json.as_bytes()).unwrap().shared_layers, 2);
    // A file from before `shared_layers`: two whole instances.
    let mut old: serde_json::Value = serde_json::from_str(&json).unwrap();
    old.as_object_mut().unwrap().remove("shared_layers");
    let read = IstarConfig::from_json(old.to_string().as_bytes()).unwrap();
    assert_eq!((read.shared_layers, read.n_layers, read.d_model), (0, 4, 192));
    // A file from before `prompt_dim`: the prompt space at the backbone's width.
    old.as_object_mut().unwrap().remove("prompt_dim");
    let read = IstarConfig::from_json(old.to_string().as_bytes()).unwrap();
    assert_eq!((read.prompt_width(), read.lifts_prompt()), (192, false));
    // Refused with the reason: no method, a field of the wrong type, not JSON.
    old.as_object_mut().unwrap().remove("method");
    assert!(IstarConfig::from_json(old.to_string().as_bytes()).unwrap_err().contains("method"));
    let bad = json.replace("\"d_model\":192", "\"d_model\":\"wide\"");
    assert!(IstarConfig::from_json(bad.as_bytes()).is_err());
    assert!(IstarConfig::from_json(b"{ not json").is_err());
}

#[test]
fn each_ablation_removes_exactly_its_component() {
    let dev = device();
    let count = |m| IstarModel::init(&IstarConfig::tiny(m), &dev).unwrap().param_counts();
    let istar = count(Method::Istar);
    assert!(istar.pre_action > 0 && istar.graph > 0 && istar.projector > 0);
    let goal = count(Method::Goal);
    assert_eq!((goal.pre_action, goal.graph, goal.projector), (0, 0, 0));
    assert_eq!(goal.total, istar.total - istar.pre_action - istar.graph - istar.projector);
    let subs = count(Method::Subs);
    assert_eq!(subs, goal);
    let no_graph = count(Method::NoGraph);
    assert_eq!(no_graph.graph, 0);
    assert_eq!(no_graph.total, istar.total - istar.graph);
    let stacked = count(Method::Stacked);
    assert_eq!((stacked.graph, stacked.projector), (0, 0));
    assert_eq!(stacked.pre_action, istar.pre_action + cfg_bridge(&IstarConfig::tiny(Method::Stacked)));
    assert_eq!(count(Method::NoAlign), istar);
    assert_eq!(count(Method::NoEntropy), istar);
    // Edge MLP is optional.
    let no_edges = IstarModel::init(&IstarConfig::tiny(Method::Istar).with_use_edges(false), &dev).unwrap().param_counts();
    assert!(no_edges.graph < istar.graph);
}

#[test]
fn a_shared_trunk_is_the_lower_layers_of_the_policy_backbone() {
    let dev = device();
    let shared = IstarConfig::tiny(Method::Istar).with_n_layers(2).with_shared_layers(1);
    let model = IstarModel::init(&shared, &dev).unwrap();
    let trunk = model.pre_action.as_ref().unwrap();
    assert_eq!(trunk.encoder.layers.len(), 1);
    assert!(model.policy.backbone.is_none());
    assert_eq!(model.policy.upper.as_ref().unwrap().encoder.layers.len(), 1);
    // Beside the graph and the projector, iSTAR on a shared trunk has what the goal-only policy
    // of the same depth has, plus the upper layers' two segment rows and final LayerNorm.
    let c = model.param_counts();
    let goal = IstarModel::init(&IstarConfig::tiny(Method::Goal).with_n_layers(2), &dev).unwrap().param_counts();
    assert_eq!(c.total - c.graph - c.projector, goal.total + 4 * shared.d_model);
    // It steps, and projects S subprompt tokens for the upper layers.
    let batch = toy_batch(&shared);
    let out = model.step(&batch, None, StepExtras::default()).unwrap();
    assert_eq!(out.subprompt.as_ref().unwrap().dims(), [2, shared.subprompt_len, shared.d_model]);
    // Refused: a trunk as deep as the whole backbone, and a trunk without a pre-action module.
    for bad in [
        IstarConfig::tiny(Method::Istar).with_n_layers(2).with_shared_layers(2),
        IstarConfig::tiny(Method::Goal).with_n_layers(2).with_shared_layers(1),
    ] {
        let e = IstarModel::init(&bad, &dev).err().unwrap();
        assert!(matches!(e, ModelError::BadConfig(_)) && e.to_string().contains("shared_layers"), "{e}");
    }
}

#[test]
fn a_narrow_prompt_space_holds_the_graph_and_the_projector_and_is_lifted_into_the_backbone() {
    let dev = device();
    let wide = IstarConfig::tiny(Method::Istar).with_n_layers(2).with_shared_layers(1);
    let narrow = wide.clone().with_prompt_dim(wide.d_model / 2);
    let p = narrow.prompt_width();
    let (mw, mn) = (IstarModel::init(&wide, &dev).unwrap(), IstarModel::init(&narrow, &dev).unwrap());
    assert!(mw.prompt.lift.is_none() && mw.concepts.is_none());
    // Nodes, the carried GRU state and the subprompt live in the prompt space; the action
    // concept a_t stays the trunk's output, and the chunk is the same shape.
    let batch = toy_batch(&narrow);
    let out = mn.step(&batch, None, StepExtras::default()).unwrap();
    assert_eq!(out.nodes.as_ref().unwrap().dims()[2], p);
    assert_eq!(out.subprompt.as_ref().unwrap().dims(), [2, narrow.subprompt_len, p]);
    let state = out.state.clone().unwrap();
    assert_eq!((state.hidden.unwrap().dims()[2], state.action.dims()[1]), (p, narrow.d_model));
    let next = mn.step(&batch, out.state, StepExtras::default()).unwrap();
    match next.action {
        ActionPrediction::Chunk(c) => assert_eq!(c.dims(), [2, narrow.chunk_len, narrow.action_dim]),
        ActionPrediction::Bins(_) => unreachable!(),
    }
    // The graph and the projector hold about a quarter of their weights at half the width.
    let (cw, cn) = (mw.param_counts(), mn.param_counts());
    assert!(cn.graph * 3 < cw.graph && cn.projector * 3 < cw.projector, "{cn:?} vs {cw:?}");
    // The structure and subprompt losses are computed in that space.
    let (_, losses) = mn.forward_train(&batch, None, None, &toy_targets(&narrow, 2)).unwrap();
    let (total, _, structure, subprompt) = losses.values();
    assert!(total.is_finite() && structure.unwrap().is_finite() && subprompt.unwrap().is_finite());
    // Refused: a prompt width that the graph's heads do not divide.
    let e = IstarModel::init(&narrow.clone().with_prompt_dim(p + 1), &dev).err().unwrap();
    assert!(matches!(e, ModelError::BadConfig(_)) && e.to_string().contains("graph_heads"), "{e}");
}

fn cfg_bridge(cfg: &IstarConfig) -> usize {
    cfg.d_model * cfg.d_model + cfg.d_model
}

#[test]
fn istar_overfits_a_handful_of_samples_and_reads_back_its_subprompt() {
    for cfg in layouts(Method::Istar) {
        overfit_and_read_back(cfg);
    }
}

fn overfit_and_read_back(cfg: IstarConfig) {
    let dev = device();
    let mut model = IstarModel::init_seeded(&cfg, &dev, 5).unwrap();
    let mut rng = Lcg(42);
    let n = 4;
    let batch: Vec<StepInput> =
        (0..n).map(|i| sample(&cfg, &mut rng, 3, vec![PromptToken::Word(1 + i as u32), PromptToken::Object(i % 3)])).collect();
    let subs: Vec<Vec<PromptToken>> = (0..n)
        .map(|i| vec![PromptToken::Word(10 + i as u32), PromptToken::Word(20 + (i as u32 % 2)), PromptToken::Object(i % 3)])
        .collect();
    let targets: Vec<StepTarget> = (0..n)
        .map(|i| StepTarget {
            action: ActionTarget::Chunk(rng.vec(cfg.chunk_len * cfg.action_dim)),
            subprompt: Some(subs[i].clone()),
            node: Some(i % 3),
        })
        .collect();
    let mut optim = AdamConfig::new().init();
    let mut first = None;
    let mut last = 0.0;
    for _ in 0..150 {
        let (_, losses) = model.forward_train(&batch, None, None, &targets).unwrap();
        last = losses.action.clone().into_scalar::<f32>();
        first.get_or_insert(last);
        let grads = GradientsParams::from_grads(losses.total.backward(), &model);
        model = optim.step(3e-3, model, grads);
    }
    let first = first.unwrap();
    eprintln!("overfit action loss {first} → {last} (shared layers {})", cfg.shared_layers);
    assert!(last < 0.3 * first, "shared layers {}: action loss {first} → {last}", cfg.shared_layers);
    let out = model.step(&batch, None, StepExtras::default()).unwrap();
    let read = model.read_back(&batch, out.subprompt.as_ref().unwrap(), &subs).unwrap();
    for (i, (idx, sim)) in read.iter().enumerate() {
        assert_eq!(*idx, i, "sample {i} read back {idx} (sim {sim})");
    }
}

#[test]
fn enc_dec_projector_runs_teacher_forced_and_free() {
    let cfg = IstarConfig::tiny(Method::Istar).with_projector(ProjectorKind::EncDec).with_head(HeadKind::Primitive);
    let model = IstarModel::init(&cfg, &device()).unwrap();
    let batch = toy_batch(&cfg);
    let targets: Vec<StepTarget> =
        toy_targets(&cfg, 2).into_iter().map(|t| StepTarget { action: ActionTarget::Bins(vec![1, 2, 3, 0, 5, 1]), ..t }).collect();
    let (out, losses) = model.forward_train(&batch, None, None, &targets).unwrap();
    assert_eq!(out.subprompt.unwrap().dims(), [2, cfg.subprompt_len, cfg.d_model]);
    let (total, _, s, p) = losses.values();
    assert!(total.is_finite() && s.is_some() && p.is_some());
    let free = model.step(&batch, None, StepExtras::default()).unwrap();
    assert_eq!(free.subprompt.unwrap().dims(), [2, cfg.subprompt_len, cfg.d_model]);
    match free.action {
        ActionPrediction::Bins(l) => assert_eq!(l.len(), 6),
        _ => panic!("primitive head gives bins"),
    }
}

#[test]
fn every_method_steps_and_computes_losses() {
    let dev = device();
    for cfg in Method::ALL.into_iter().flat_map(layouts) {
        let m = cfg.method;
        let model = IstarModel::init(&cfg, &dev).unwrap();
        let batch = toy_batch(&cfg);
        let subs = vec![vec![PromptToken::Word(5)], vec![PromptToken::Word(6), PromptToken::Object(1)]];
        let given = (m == Method::Subs).then_some(subs.as_slice());
        let (_, losses) = model.forward_train(&batch, None, given, &toy_targets(&cfg, 2)).unwrap();
        let (total, _, s, p) = losses.values();
        assert!(total.is_finite(), "{m:?}");
        assert_eq!(s.is_some(), m.has_graph(), "{m:?}");
        assert_eq!(p.is_some(), m.has_projector(), "{m:?}");
    }
    let subs_model = IstarModel::init(&IstarConfig::tiny(Method::Subs), &dev).unwrap();
    assert!(matches!(
        subs_model.step(&toy_batch(&IstarConfig::tiny(Method::Subs)), None, StepExtras::default()),
        Err(ModelError::Missing(_))
    ));
}

#[test]
fn bad_input_gives_clear_errors() {
    let cfg = IstarConfig::tiny(Method::Istar);
    let model = IstarModel::init(&cfg, &device()).unwrap();
    let good = toy_batch(&cfg);
    let run = |b: Vec<StepInput>| model.step(&b, None, StepExtras::default()).err().unwrap();

    let mut b = good.clone();
    b[1].objects[0].pop();
    let e = run(b);
    assert!(matches!(e, ModelError::ObjectFeatureLength { sample: 1, object: 0, .. }), "{e}");
    assert!(e.to_string().contains("features"));

    let mut b = good.clone();
    b[0].prompt.clear();
    assert_eq!(run(b), ModelError::EmptyPrompt { sample: 0 });

    let mut b = good.clone();
    b[0].objects = vec![vec![0.0; cfg.obj_feat_dim]; cfg.max_objects + 1];
    assert!(matches!(run(b), ModelError::TooManyObjects { .. }));

    let mut b = good.clone();
    b[0].prompt.push(PromptToken::Word(cfg.vocab_size as u32));
    assert!(matches!(run(b), ModelError::WordOutOfVocab { .. }));

    let mut b = good.clone();
    b[1].prompt.push(PromptToken::Object(5));
    assert!(matches!(run(b), ModelError::MissingObject { sample: 1, slot: 5, objects: 2 }));

    let mut b = good.clone();
    b[0].proprio.push(0.0);
    assert!(matches!(run(b), ModelError::ProprioLength { .. }));

    assert_eq!(run(vec![]), ModelError::EmptyBatch);
}

/// `trunk_goal` adds no weight: the same parameters, and the upper layers read the goal
/// prompt's trunk states as well, so the chunk changes, and it follows the goal's words there
/// where without it only the trunk's scene states carry them.
#[test]
fn above_the_trunk_the_policy_can_read_the_goals_states() {
    let dev = Device::flex();
    let base = IstarConfig::tiny(Method::Istar).with_n_layers(2).with_shared_layers(1);
    let without = IstarModel::init(&base, &dev).unwrap();
    let cfg = base.clone().with_trunk_goal(true);
    let with = IstarModel { cfg: cfg.clone(), ..without.clone() };
    assert_eq!(IstarModel::init(&cfg, &dev).unwrap().param_counts(), without.param_counts());
    let batch = toy_batch(&base);
    let chunk = |m: &IstarModel| match m.step(&batch, None, StepExtras::default()).unwrap().action {
        ActionPrediction::Chunk(t) => to_vec(t),
        ActionPrediction::Bins(_) => unreachable!(),
    };
    let (a, b) = (chunk(&without), chunk(&with));
    assert!(a.iter().zip(&b).any(|(x, y)| (x - y).abs() > 1e-6), "the goal's states change what the policy reads");
    let e = IstarModel::init(&IstarConfig::tiny(Method::Istar).with_trunk_goal(true), &dev).err().unwrap();
    assert!(e.to_string().contains("trunk_goal"), "{e}");
    // A file written before the field reads as a model without it.
    let mut json: serde_json::Value = serde_json::to_value(&cfg).unwrap();
    json.as_object_mut().unwrap().remove("trunk_goal");
    assert!(!IstarConfig::from_json(json.to_string().as_bytes()).unwrap().trunk_goal);
}

#[test]
fn a_sample_gets_the_same_outputs_alone_and_in_a_batch_with_more_objects() {
    // Object tokens are padded only to the batch's most objects: sample 1 (2 objects) runs with
    // 2 object tokens alone and with 3 (one masked) beside sample 0. Over two steps, graph
    // state carried, every method's chunk and subprompt must agree.
    let dev = Device::flex();
    for cfg in Method::ALL.into_iter().flat_map(layouts) {
        let method = (cfg.method, cfg.shared_layers);
        let model = IstarModel::init(&cfg, &dev).unwrap();
        let batch = toy_batch(&cfg);
        let subs: Vec<Vec<PromptToken>> = vec![vec![PromptToken::Word(5)]; 2];
        let extras = |n: usize| StepExtras { subtasks: Some(&subs[..n]), teacher_subprompts: None, policy_teacher: None };
        let (mut both, mut alone) = (None, None);
        for step in 0..2 {
            let a = model.step(&batch, both.take(), extras(2)).unwrap();
            let s = model.step(&batch[1..], alone.take(), extras(1)).unwrap();
            let flat = |p: &ActionPrediction| match p {
                ActionPrediction::Chunk(t) => to_vec(t.clone()),
                ActionPrediction::Bins(_) => unreachable!(),
            };
            let (fa, fs) = (flat(&a.action), flat(&s.action));
            let k = fs.len();
            for (x, y) in fa[k..].iter().zip(&fs) {
                assert!((x - y).abs() < 1e-5, "{method:?} step {step}: chunk {x} vs {y}");
            }
            if let (Some(pa), Some(ps)) = (&a.subprompt, &s.subprompt) {
                let (pa, ps) = (to_vec(pa.clone()), to_vec(ps.clone()));
                let k = ps.len();
                for (x, y) in pa[k..].iter().zip(&ps) {
                    assert!((x - y).abs() < 1e-5, "{method:?} step {step}: subprompt {x} vs {y}");
                }
            }
            // The carried GRU state agrees on sample 1's nodes, and is zero at its missing object.
            let hidden = |st: &Option<GraphState>| st.as_ref().and_then(|g| g.hidden.clone());
            if let (Some(ha), Some(hs)) = (hidden(&a.state), hidden(&s.state)) {
                let ([_, na, d], [_, ns, _]) = (ha.dims(), hs.dims());
                let (ha, hs) = (to_vec(ha), to_vec(hs));
                let row_a = |i: usize| &ha[(na + i) * d..(na + i + 1) * d]; // sample 1 of the batch
                let row_s = |i: usize| &hs[i * d..(i + 1) * d];
                for (i, j) in (0..ns - 1).map(|i| (i, i)).chain([(na - 1, ns - 1)]) {
                    for (x, y) in row_a(i).iter().zip(row_s(j)) {
                        assert!((x - y).abs() < 1e-5, "{method:?} step {step}: hidden {x} vs {y}");
                    }
                }
                assert!(row_a(ns - 1).iter().all(|x| *x == 0.0), "{method:?}: a missing object has no state");
            }
            both = a.state;
            alone = s.state;
        }
    }
}

#[test]
fn the_pad_target_pulls_the_tokens_past_the_subprompt_to_zero() {
    use super::loss::pad_target_loss;
    let dev = Device::flex();
    let pred = Tensor::<3>::from_data(burn::tensor::TensorData::new(vec![1.0f32, 1.0, 3.0, 3.0, 0.0, 0.0, 2.0, 0.0], [2, 2, 2]), &dev);
    // Sample 0: token 1 is padding (3, 3 → mean square 9); sample 1: token 1 is padding (2, 0 → 2).
    let mask = Tensor::<2>::from_data(burn::tensor::TensorData::new(vec![1.0f32, 0.0, 1.0, 0.0], [2, 2]), &dev);
    assert!((to_vec(pad_target_loss(pred.clone(), mask))[0] - 5.5).abs() < 1e-6);
    let none = Tensor::<2>::ones([2, 2], &dev);
    assert_eq!(to_vec(pad_target_loss(pred, none))[0], 0.0, "no padding, no pad loss");
    // In the model: with w_pad > 0 the subprompt loss grows by the pad term, with 0 it is as before.
    let cfg = IstarConfig::tiny(Method::Istar);
    let model = IstarModel::init(&cfg, &device()).unwrap();
    let batch = toy_batch(&cfg);
    let targets = toy_targets(&cfg, 2);
    let (_, plain) = model.forward_train(&batch, None, None, &targets).unwrap();
    let padded = IstarModel { cfg: cfg.clone().with_w_pad(1.0), ..model.clone() };
    let (_, with_pad) = padded.forward_train(&batch, None, None, &targets).unwrap();
    let (p0, p1) = (plain.values().3.unwrap(), with_pad.values().3.unwrap());
    assert!(p1 > p0, "the pad term adds to the subprompt loss: {p0} -> {p1}");
}

#[test]
fn scheduled_sampling_feeds_the_policy_the_true_subprompt() {
    let cfg = IstarConfig::tiny(Method::Istar);
    let model = IstarModel::init(&cfg, &device()).unwrap();
    let batch = toy_batch(&cfg);
    let targets = toy_targets(&cfg, 2);
    let action = |mix: Option<&[bool]>| {
        let (out, _) = model.forward_train_mixed(&batch, None, None, &targets, mix).unwrap();
        match out.action {
            ActionPrediction::Chunk(t) => to_vec(t),
            _ => unreachable!(),
        }
    };
    let free = action(None);
    assert_eq!(action(Some(&[false, false])), free, "no sample mixed: the projected subprompt");
    let first = action(Some(&[true, false]));
    let per = cfg.chunk_len * cfg.action_dim;
    assert_ne!(first[..per], free[..per], "sample 0 reads its true subprompt");
    assert_eq!(first[per..], free[per..], "sample 1 still reads the projected one");
    assert!(model.forward_train_mixed(&batch, None, None, &targets, Some(&[true])).is_err(), "one flag per sample");
}

/// The chunk loss compares the head's output with the recorded target (rotations in radians)
/// scaled by the model's `rot_scale`, each rotation error weighted by `w_rot`; the same
/// parameters under another scale or weight give the loss computed here by hand.
#[test]
fn the_chunk_loss_scales_and_weighs_the_rotations_as_configured() {
    let dev = device();
    let base = IstarConfig::tiny(Method::Goal);
    let model = IstarModel::init(&base, &dev).unwrap();
    let batch = toy_batch(&base);
    let targets = toy_targets(&base, 2);
    let pred = match model.step(&batch, None, StepExtras::default()).unwrap().action {
        ActionPrediction::Chunk(t) => to_vec(t),
        ActionPrediction::Bins(_) => unreachable!("a chunk head"),
    };
    let a = base.action_dim;
    for (rot_scale, w_rot) in [(1.0f32, 1.0f64), (10.0, 1.0), (1.0, 10.0), (3.0, 0.5)] {
        let mut m = model.clone();
        m.cfg = base.clone().with_rot_scale(rot_scale).with_w_rot(w_rot);
        let (_, action, _, _) = m.forward_train(&batch, None, None, &targets).unwrap().1.values();
        let (mut sum, mut n) = (0.0f64, 0usize);
        for (b, t) in targets.iter().enumerate() {
            let ActionTarget::Chunk(t) = &t.action else { unreachable!() };
            for (i, v) in t.iter().enumerate() {
                let rot = crate::data::features::ROT_DIMS.contains(&(i % a));
                let (s, w) = if rot { (rot_scale, w_rot) } else { (1.0, 1.0) };
                sum += w * (pred[b * t.len() + i] - v * s).abs() as f64;
                n += 1;
            }
        }
        let want = sum / n as f64;
        assert!((action as f64 - want).abs() < 1e-4 * want.max(1.0), "rot_scale {rot_scale}, w_rot {w_rot}: {action} vs {want}");
    }
}

/// Without memory across queries a carried state changes nothing: the model is a function of
/// the current observation and prompt, as at an episode's first query.
#[test]
fn without_memory_a_carried_state_is_ignored() {
    let dev = device();
    let batch = toy_batch(&IstarConfig::tiny(Method::Istar));
    let outputs = |memory: bool| {
        let model = IstarModel::init(&IstarConfig::tiny(Method::Istar).with_memory(memory), &dev).unwrap();
        let first = model.step(&batch, None, StepExtras::default()).unwrap();
        let fresh = model.step(&batch, None, StepExtras::default()).unwrap();
        let carried = model.step(&batch, first.state, StepExtras::default()).unwrap();
        let chunk = |o: &StepOutput| match &o.action {
            ActionPrediction::Chunk(t) => to_vec(t.clone()),
            ActionPrediction::Bins(_) => unreachable!("a chunk head"),
        };
        (chunk(&fresh), chunk(&carried))
    };
    let (fresh, carried) = outputs(true);
    assert!(fresh.iter().zip(&carried).map(|(x, y)| (x - y).abs()).sum::<f32>() > 1e-4, "with memory the state matters");
    let (fresh, carried) = outputs(false);
    assert_eq!(fresh, carried, "without memory the state is ignored");
}

/// The training loop runs a method without a recurrent state on a window's `bptt` slices as one
/// batch: that is the same loss because every loss is a mean over equal-sized samples.
#[test]
fn one_batch_has_the_loss_of_its_equal_slices_averaged() {
    for method in [Method::Goal, Method::Subs, Method::Istar] {
        let cfg = IstarConfig::tiny(method).with_memory(false);
        let model = IstarModel::init(&cfg, &device()).unwrap();
        let mut rng = Lcg(3);
        let batch: Vec<StepInput> = (0..4)
            .map(|i| sample(&cfg, &mut rng, if i == 0 { 2 } else { 3 }, vec![PromptToken::Word(1 + i as u32), PromptToken::Object(0)]))
            .collect();
        let targets = toy_targets(&cfg, 4);
        let subs: Vec<Vec<PromptToken>> = (0..4).map(|i| vec![PromptToken::Word(5 + i), PromptToken::Object(1)]).collect();
        let subs = (method == Method::Subs).then_some(&subs[..]);
        let total = |r: core::ops::Range<usize>| {
            let s = subs.map(|s| &s[r.clone()]);
            model.forward_train(&batch[r.clone()], None, s, &targets[r]).unwrap().1.values().0 as f64
        };
        let (whole, halves) = (total(0..4), (total(0..2) + total(2..4)) / 2.0);
        assert!((whole - halves).abs() < 1e-5 * whole.abs().max(1.0), "{method:?}: {whole} vs {halves}");
    }
}

#[test]
fn int8_rounding_keeps_every_parameter_within_half_a_step() {
    use crate::model::weights::{fake_quantize_int8, quantize_int8};
    let mut v = vec![0.5, -1.27, 0.0, 0.003, 1.0];
    quantize_int8(&mut v);
    let s = 1.27 / 127.0;
    for (q, x) in v.iter().zip([0.5f32, -1.27, 0.0, 0.003, 1.0]) {
        assert!((q - x).abs() <= s / 2.0 + 1e-7, "{x} became {q}");
        assert!(((q / s).round() - q / s).abs() < 1e-3, "{q} is a multiple of the scale");
    }
    assert_eq!(v[1], -1.27, "the largest magnitude is kept");
    let mut zeros = vec![0.0; 4];
    quantize_int8(&mut zeros);
    assert_eq!(zeros, vec![0.0; 4]);
    // A whole model: the same shapes, every tensor on its own 255 levels.
    let cfg = IstarConfig::tiny(Method::Istar);
    let model = IstarModel::init(&cfg, &device()).unwrap();
    let q = fake_quantize_int8(&model);
    let (a, b) = (weights::to_bytes(&model).unwrap(), weights::to_bytes(&q).unwrap());
    assert_eq!(a.len(), b.len(), "the same parameters");
    assert_ne!(a, b, "the parameters were rounded");
}

#[test]
fn int8_blocks_round_each_block_on_its_own_scale() {
    use crate::model::weights::{fake_quantize_int8, fake_quantize_int8_blocks, quantize_int8_blocks};
    // Two blocks of two and a shorter last one: each keeps its own largest magnitude, so the
    // small values of the second block are not flattened by the first block's 100.
    let x = [100.0f32, -3.0, 0.02, -0.011, 0.5];
    let mut v = x.to_vec();
    quantize_int8_blocks(&mut v, 2);
    for (i, (q, x)) in v.iter().zip(x).enumerate() {
        let s = [100.0f32, 0.02, 0.5][i / 2] / 127.0;
        assert!((q - x).abs() <= s / 2.0 + 1e-7, "element {i}: {x} became {q}");
    }
    assert_eq!((v[0], v[2], v[4]), (100.0, 0.02, 0.5), "each block keeps its largest magnitude");
    assert_ne!(v[3], 0.0, "per tensor, -0.011 would round to 0 (a step of {})", 100.0 / 127.0);
    // A whole model: finer blocks keep it closer to the original than one scale per tensor.
    let cfg = IstarConfig::tiny(Method::Istar);
    let model = IstarModel::init(&cfg, &device()).unwrap();
    struct Values(Vec<f32>);
    impl burn::module::ModuleVisitor for Values {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            self.0.extend(crate::model::tensors::to_vec(param.val()));
        }
    }
    let values = |m: &IstarModel| {
        let mut v = Values(Vec::new());
        burn::module::Module::visit(m, &mut v);
        v.0
    };
    let orig = values(&model);
    let err = |q: &IstarModel| {
        let v = values(q);
        assert_eq!(v.len(), orig.len(), "the same parameters");
        orig.iter().zip(v).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>()
    };
    let (tensor, blocks) = (err(&fake_quantize_int8(&model)), err(&fake_quantize_int8_blocks(&model, 32)));
    assert!(blocks > 0.0 && blocks < tensor, "blocks of 32: squared error {blocks}, per tensor {tensor}");
}

#[test]
fn smoothed_bin_targets_give_credit_to_near_bins() {
    use super::loss::{bins_cross_entropy, bins_soft_cross_entropy, smoothed_bin_target};
    // The target distribution: sums to 1, peaks at the true bin, symmetric; headings wrap.
    let q = smoothed_bin_target(10, 0, 1.0, true);
    assert!((q.iter().sum::<f32>() - 1.0).abs() < 1e-6);
    assert!(q.iter().all(|x| *x <= q[0]), "the true bin is the most likely");
    assert!((q[1] - q[9]).abs() < 1e-7, "a heading wraps around: bin 9 is next to bin 0");
    let lin = smoothed_bin_target(10, 0, 1.0, false);
    assert!(lin[9] < 1e-9 && (lin[1] - q[1]).abs() > 0.0, "a position does not wrap");
    assert_eq!(smoothed_bin_target(5, 3, 0.0, false), vec![0.0, 0.0, 0.0, 1.0, 0.0], "sigma 0 is one-hot");
    // The loss: with one-hot targets a prediction one bin off costs what one nine bins off does;
    // smoothed, the near miss costs less.
    let dev = device();
    let peaked = |at: usize| {
        let v: Vec<f32> = (0..20).map(|j| if j == at { 8.0 } else { 0.0 }).collect();
        Tensor::<2>::from_data(burn::tensor::TensorData::new(v, [1, 20]), &dev)
    };
    let target = Tensor::<2, burn::tensor::Int>::from_data(burn::tensor::TensorData::new(vec![5i64], [1, 1]), &dev);
    let soft = |s: f32| Tensor::<2>::from_data(burn::tensor::TensorData::new(smoothed_bin_target(20, 5, s, false), [1, 20]), &dev);
    let hard = |at| to_vec(bins_cross_entropy(&[peaked(at)], target.clone()))[0];
    let smooth = |at, s| to_vec(bins_soft_cross_entropy(&[peaked(at)], &[soft(s)]))[0];
    assert!((hard(6) - hard(14)).abs() < 1e-5, "one-hot: {} vs {}", hard(6), hard(14));
    assert!(smooth(6, 1.5) + 1.0 < smooth(14, 1.5), "smoothed: near {} vs far {}", smooth(6, 1.5), smooth(14, 1.5));
    // A tiny sigma is the one-hot loss.
    assert!((smooth(6, 1e-3) - hard(6)).abs() < 1e-4);
}

#[test]
fn bin_sigma_smooths_the_primitive_loss_of_the_same_weights() {
    let cfg = IstarConfig::tiny(Method::Goal).with_head(HeadKind::Primitive);
    assert!(cfg.clone().with_bin_sigma(-1.0).validate().is_err(), "a negative sigma is refused");
    let model = IstarModel::init(&cfg, &device()).unwrap();
    let mut smoothed = model.clone();
    smoothed.cfg.bin_sigma = 1.5;
    let batch = toy_batch(&cfg);
    let targets: Vec<StepTarget> =
        toy_targets(&cfg, 2).into_iter().map(|t| StepTarget { action: ActionTarget::Bins(vec![1, 2, 3, 0, 5, 1]), ..t }).collect();
    let loss = |m: &IstarModel| to_vec(m.forward_train(&batch, None, None, &targets).unwrap().1.action)[0];
    let (hard, soft) = (loss(&model), loss(&smoothed));
    // Smoothed targets have entropy, so the same logits cost more or less, never the same.
    assert!(hard.is_finite() && soft.is_finite() && (hard - soft).abs() > 1e-4, "one-hot {hard}, smoothed {soft}");
}

#[test]
fn weight_decay_shrinks_the_embedding_of_a_word_no_sample_uses() {
    use crate::train::{optimizer, TrainConfig};
    let cfg = IstarConfig::tiny(Method::Goal);
    let batch = toy_batch(&cfg); // words 1, 2 and 3 only
    let targets = toy_targets(&cfg, 2);
    let unused = cfg.vocab_size - 1;
    assert!(unused > 3, "a word the toy batch does not use");
    let row = |m: &IstarModel| -> f32 {
        let table = m.prompt.word.weight.val(); // [vocab, p]
        let p = table.dims()[1];
        let w = to_vec(table.slice([unused..unused + 1, 0..p]));
        w.iter().map(|x| x * x).sum::<f32>().sqrt()
    };
    let train = |decay: f64| {
        let dev = device();
        let mut model = IstarModel::init_seeded(&cfg, &dev, 3).unwrap();
        let start = row(&model);
        let mut tc = TrainConfig::new(Method::Goal, crate::data::features::ModelSize::Tiny, 0);
        tc.weight_decay = decay;
        tc.validate().unwrap();
        let mut optim = optimizer(&tc);
        for _ in 0..30 {
            let (_, losses) = model.forward_train(&batch, None, None, &targets).unwrap();
            let grads = GradientsParams::from_grads(losses.total.backward(), &model);
            model = optim.step(1e-2, model, grads);
        }
        (start, row(&model))
    };
    let (start, kept) = train(0.0);
    assert!(start > 0.0 && (kept - start).abs() < 1e-6, "without decay an unused embedding stays as initialised: {start} → {kept}");
    let (start, decayed) = train(0.1);
    assert!(decayed < 0.8 * start, "with decay it shrinks: {start} → {decayed}");
    let mut bad = TrainConfig::new(Method::Goal, crate::data::features::ModelSize::Tiny, 0);
    bad.weight_decay = -0.1;
    assert!(bad.validate().is_err(), "a negative decay is refused");
}

/// The pointer head (issue 21): per pose, logits over the sample's own object tokens (a padding
/// token never wins), then the offsets and the heading; every layout gives it the object
/// tokens' states; its loss is finite and falls when trained; a target that points past a
/// sample's tokens is refused.
#[test]
fn the_pointer_head_points_only_at_a_samples_own_tokens_and_learns() {
    use crate::train::{optimizer, TrainConfig};
    for cfg in layouts(Method::Istar).into_iter().chain([IstarConfig::tiny(Method::Goal)]) {
        let cfg = cfg.with_head(HeadKind::Pointer).with_offset_bins(5).with_offset_range(0.1);
        let mut model = IstarModel::init(&cfg, &device()).unwrap();
        let batch = toy_batch(&cfg); // 3 and 2 objects
        let out = model.step(&batch, None, StepExtras::default()).unwrap();
        let ActionPrediction::Bins(parts) = &out.action else { panic!("the pointer head predicts bins") };
        assert_eq!(parts.len(), cfg.n_poses * 4);
        for (k, part) in parts.iter().enumerate() {
            let want = [3, cfg.offset_bins, cfg.offset_bins, cfg.rot_bins][k % 4];
            assert_eq!(part.dims(), [2, want], "part {k}");
        }
        let pick = to_vec(parts[0].clone());
        assert!(pick[5] < -1e8 && pick[3..5].iter().all(|v| v.abs() < 1e3), "the second sample's third token is padding: {pick:?}");
        let targets: Vec<StepTarget> = toy_targets(&cfg, 2)
            .into_iter()
            .enumerate()
            .map(|(i, t)| StepTarget { action: ActionTarget::Bins(vec![i as u32, 1, 2, 3, 1, 4, 0, 2]), ..t })
            .collect();
        let tc = TrainConfig::new(Method::Istar, crate::data::features::ModelSize::Tiny, 0);
        let mut optim = optimizer(&tc);
        let mut losses = Vec::new();
        for _ in 0..15 {
            let (_, l) = model.forward_train(&batch, None, None, &targets).unwrap();
            losses.push(to_vec(l.action.clone())[0]);
            let grads = GradientsParams::from_grads(l.total.backward(), &model);
            model = optim.step(3e-3, model, grads);
        }
        assert!(losses.iter().all(|l| l.is_finite()) && losses[14] < 0.5 * losses[0], "{losses:?}");
        let mut bad = targets.clone();
        bad[1].action = ActionTarget::Bins(vec![2, 1, 2, 3, 1, 4, 0, 2]);
        assert!(matches!(model.forward_train(&batch, None, None, &bad), Err(ModelError::BadTarget { sample: 1, .. })));
    }
}
