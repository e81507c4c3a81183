//! The model's face of the VIMA-style suite: its vocabulary, the object tokens of a scene and
//! of a multimodal prompt, the primitive as bins, and the subtask labels.
//!
//! VIMA embeds each prompt image by its objects (an object crop is one object, a scene image
//! the objects it shows). Here the same objects are tokens: the scene's objects first (in the
//! observation's order), then every object the prompt shows, each marked with where it comes
//! from (the scene, a crop, or scene image k). A prompt part that shows objects becomes
//! references to their tokens, so the model reads a prompt image through the same object
//! encoder as the scene, as VIMA does.
use crate::data::features::{proprio, ModelSize, PROPRIO_DIM};
use crate::data::vocab::{PromptError, Vocab};
use crate::model::{HeadKind, IstarConfig, Method, PromptToken, StepInput};
use crate::prelude::*;
use crate::robot::observation::{ObjectToken, Observation};
use crate::sim::object::{Colour, ObjectDesc, ObjectId, Shape};
use crate::vima::primitive::{PickPlace, TablePose};
use crate::vima::prompt::{MultiPrompt, Part};
use crate::vima::tasks::{Goal, VimaInstance, VimaTask, ANGLES, NOVEL_ADJECTIVES, NOVEL_NOUNS, POSE_TOLERANCE, YAW_TOLERANCE};
use core::f32::consts::PI;

/// Scene images a prompt shows at most (`follow_order`, `follow_motion`: three).
pub const MAX_IMAGES: usize = 3;
/// Where an object token comes from: the scene, a crop in the prompt, scene image 1..=3.
const SOURCES: usize = 2 + MAX_IMAGES;
/// Frequencies of the position's Fourier features.
const POSITION_FREQUENCIES: usize = 6;
/// Features per object token: position (3, first: the graph's edges read it), heading as
/// cos/sin of θ and 2θ (4), size (3), shape one-hot (14), colour one-hot (13), source (5),
/// and the position on the bins' table area as Fourier features (2 × 2 × 6): the head picks
/// one of 50–100 bins per coordinate, and a bin is a narrow bump of the position that a
/// linear map of sines and cosines draws easily, of raw metres hardly.
pub const VIMA_FEAT_DIM: usize = 3 + 4 + 3 + Shape::EVERY.len() + Colour::EVERY.len() + SOURCES + 4 * POSITION_FREQUENCIES;
/// Object tokens at most: up to 6 scene objects and the objects of the prompt's images.
pub const VIMA_MAX_OBJECTS: usize = 24;
/// Longest prompt, in tokens (a scene image counts one token per object it shows).
pub const VIMA_MAX_PROMPT: usize = 40;
/// Subprompt length S: "put {0} into {1}".
pub const VIMA_SUBPROMPT_LEN: usize = 4;
/// The table area the position bins cover, metres (the suite places objects in
/// x ∈ [0.15, 0.37], y ∈ [−0.22, 0.22]; the margin takes objects pushed aside).
pub const X_BOUNDS: (f32, f32) = (0.08, 0.44);
pub const Y_BOUNDS: (f32, f32) = (-0.28, 0.28);

/// Words of the subtask prompts (labels of the structure and subprompt losses).
pub const SUBTASK_WORDS: [&str; 6] = ["put", "into", "move", "rotate", "restore", "then"];

/// The suite's closed vocabulary: every template's words (L4's too, so that an L4 prompt can
/// be encoded; training never shows them), the words drawn per episode (colours, angles,
/// directions, made-up words) and the subtask words.
pub fn vima_vocab() -> Vocab {
    let angles: Vec<String> = ANGLES.iter().map(|a| a.to_string()).collect();
    let template_words = VimaTask::ALL.iter().flat_map(|t| t.template().split_whitespace()).filter(|w| !w.starts_with('{'));
    Vocab::from_words(
        template_words
            .chain(Colour::EVERY.iter().map(|c| c.adjective()))
            .chain(angles.iter().map(String::as_str))
            .chain(["north", "south", "east", "west"])
            .chain(NOVEL_NOUNS)
            .chain(NOVEL_ADJECTIVES)
            .chain(SUBTASK_WORDS),
    )
}

/// The model configuration of the VIMA-style suite: the primitive head, the suite's tokens.
/// [`vima_config_with`] chooses the head.
pub fn vima_config(method: Method, size: ModelSize) -> IstarConfig {
    vima_config_with(method, size, HeadKind::Primitive)
}

/// [`vima_config`] with the action head `head`: VIMA's absolute bins ([`HeadKind::Primitive`])
/// or the pointer over object tokens ([`HeadKind::Pointer`]).
pub fn vima_config_with(method: Method, size: ModelSize, head: HeadKind) -> IstarConfig {
    let base = match size {
        ModelSize::Small => IstarConfig::small(method),
        ModelSize::Large => IstarConfig::large(method),
        ModelSize::Narrow => IstarConfig::narrow(method),
        ModelSize::Tiny => IstarConfig::tiny(method).with_d_model(48).with_head_hidden(64),
    };
    base.with_vocab_size(vima_vocab().len())
        .with_max_prompt_len(VIMA_MAX_PROMPT)
        .with_obj_feat_dim(VIMA_FEAT_DIM)
        .with_max_objects(VIMA_MAX_OBJECTS)
        .with_proprio_dim(PROPRIO_DIM)
        .with_subprompt_len(VIMA_SUBPROMPT_LEN)
        .with_head(head)
        .with_x_bins(50)
        .with_y_bins(100)
        .with_rot_bins(50)
        .with_n_poses(2)
}

/// Heading about the vertical of a quaternion `[x, y, z, w]`.
fn heading(q: [f32; 4]) -> f32 {
    let [x, y, z, w] = q;
    libm::atan2f(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
}

fn features(shape: Shape, colour: Colour, size: [f32; 3], position: [f32; 3], yaw: f32, source: usize) -> Vec<f32> {
    let mut f = Vec::with_capacity(VIMA_FEAT_DIM);
    f.extend_from_slice(&position);
    f.extend_from_slice(&[libm::cosf(yaw), libm::sinf(yaw), libm::cosf(2.0 * yaw), libm::sinf(2.0 * yaw)]);
    f.extend_from_slice(&size);
    f.extend(Shape::EVERY.iter().map(|s| (*s == shape) as u8 as f32));
    f.extend(Colour::EVERY.iter().map(|c| (*c == colour) as u8 as f32));
    f.extend((0..SOURCES).map(|s| (s == source) as u8 as f32));
    let u = (position[0] - X_BOUNDS.0) / (X_BOUNDS.1 - X_BOUNDS.0);
    let v = (position[1] - Y_BOUNDS.0) / (Y_BOUNDS.1 - Y_BOUNDS.0);
    for c in [u, v] {
        for k in 0..POSITION_FREQUENCIES {
            let a = PI * (1 << k) as f32 * c;
            f.extend_from_slice(&[libm::sinf(a), libm::cosf(a)]);
        }
    }
    f
}

fn scene_token(t: &ObjectToken) -> Vec<f32> {
    features(t.shape, t.colour, t.size, t.position, heading(t.orientation), 0)
}

fn shown_token(d: &ObjectDesc, at: Option<(f32, f32, f32)>, source: usize) -> Vec<f32> {
    let size = d.dims.half.map(|h| 2.0 * h);
    match at {
        Some((x, y, yaw)) => features(d.shape, d.colour, size, [x, y, 0.0], yaw, source),
        // A crop has no pose: its position and heading features are zero.
        None => {
            let mut f = features(d.shape, d.colour, size, [0.0; 3], 0.0, source);
            f[3..7].fill(0.0);
            f[VIMA_FEAT_DIM - 4 * POSITION_FREQUENCIES..].fill(0.0);
            f
        }
    }
}

/// The token index of a scene object in an observation.
pub fn slot_of(obs: &Observation, id: ObjectId) -> Option<usize> {
    obs.overhead.iter().position(|t| t.slot == id.0)
}

/// The model's input for a prompt and an observation: the scene's object tokens, then the
/// prompt's (crops, then each scene image's objects, in the order the prompt shows them).
pub fn encode(vocab: &Vocab, prompt: &MultiPrompt, obs: &Observation) -> Result<StepInput, PromptError> {
    if prompt.parts.is_empty() {
        return Err(PromptError::Empty);
    }
    let mut objects: Vec<Vec<f32>> = obs.overhead.iter().map(scene_token).collect();
    let mut image_slots: Vec<Option<Vec<usize>>> = vec![None; prompt.scenes.len()];
    let mut tokens = Vec::with_capacity(prompt.parts.len());
    for (i, part) in prompt.parts.iter().enumerate() {
        match part {
            Part::Word(w) => tokens.push(PromptToken::Word(vocab.id(w).ok_or(PromptError::UnknownWord {
                word: w.clone(),
                position: i,
                suggestion: None,
            })?)),
            Part::Object(id) => tokens.push(PromptToken::Object(slot_of(obs, *id).ok_or(PromptError::UnknownObject {
                phrase: format!("object {}", id.0),
                position: i,
                scene: Vec::new(),
            })?)),
            Part::Look(d) => {
                tokens.push(PromptToken::Object(objects.len()));
                objects.push(shown_token(d, None, 1));
            }
            Part::Scene(k) => {
                let Some(image) = prompt.scenes.get(*k) else {
                    return Err(PromptError::UnknownObject { phrase: format!("scene image {k}"), position: i, scene: Vec::new() });
                };
                if image_slots[*k].is_none() {
                    let source = 2 + (*k).min(MAX_IMAGES - 1);
                    let first = objects.len();
                    for s in &image.objects {
                        objects.push(shown_token(&s.desc, Some((s.placement.x, s.placement.y, s.placement.yaw)), source));
                    }
                    image_slots[*k] = Some((first..objects.len()).collect());
                }
                tokens.extend(image_slots[*k].iter().flatten().map(|s| PromptToken::Object(*s)));
            }
        }
    }
    Ok(StepInput { prompt: tokens, objects, proprio: proprio(obs) })
}

/// Wraps an angle into [−π, π).
fn wrap(a: f32) -> f32 {
    let t = libm::fmodf(a + PI, 2.0 * PI);
    if t < 0.0 {
        t + PI
    } else {
        t - PI
    }
}

fn to_bin(v: f32, (lo, hi): (f32, f32), n: usize) -> u32 {
    let t = ((v - lo) / (hi - lo) * n as f32).floor();
    if t.is_nan() {
        return 0;
    }
    t.clamp(0.0, (n - 1) as f32) as u32
}

fn of_bin(i: u32, (lo, hi): (f32, f32), n: usize) -> f32 {
    lo + (i.min(n as u32 - 1) as f32 + 0.5) * (hi - lo) / n as f32
}

/// A primitive as the head's bins `[x, y, heading]` of the pick pose, then of the place pose,
/// whose heading bin is the turn from the pick heading (so a decoded primitive never asks the
/// wrist for more than half a turn).
pub fn primitive_bins(cfg: &IstarConfig, p: &PickPlace) -> Vec<u32> {
    let turn = wrap(p.place.yaw - p.pick.yaw);
    vec![
        to_bin(p.pick.x, X_BOUNDS, cfg.x_bins),
        to_bin(p.pick.y, Y_BOUNDS, cfg.y_bins),
        to_bin(wrap(p.pick.yaw), (-PI, PI), cfg.rot_bins),
        to_bin(p.place.x, X_BOUNDS, cfg.x_bins),
        to_bin(p.place.y, Y_BOUNDS, cfg.y_bins),
        to_bin(turn, (-PI, PI), cfg.rot_bins),
    ]
}

/// The primitive at the centres of its bins (the inverse of [`primitive_bins`], up to a bin).
pub fn primitive_of_bins(cfg: &IstarConfig, bins: &[u32]) -> Option<PickPlace> {
    let [px, py, pr, lx, ly, lr] = <[u32; 6]>::try_from(bins).ok()?;
    let pick =
        TablePose { x: of_bin(px, X_BOUNDS, cfg.x_bins), y: of_bin(py, Y_BOUNDS, cfg.y_bins), yaw: of_bin(pr, (-PI, PI), cfg.rot_bins) };
    let turn = of_bin(lr, (-PI, PI), cfg.rot_bins);
    let place = TablePose { x: of_bin(lx, X_BOUNDS, cfg.x_bins), y: of_bin(ly, Y_BOUNDS, cfg.y_bins), yaw: pick.yaw + turn };
    Some(PickPlace { pick, place })
}

/// Where an object token's source one-hot starts among its features.
const SOURCE_AT: usize = 10 + Shape::EVERY.len() + Colour::EVERY.len();

/// An object token's position on the table, `None` for a prompt's crop (which has none).
pub fn token_xy(features: &[f32]) -> Option<(f32, f32)> {
    if features.get(SOURCE_AT + 1) == Some(&1.0) {
        return None;
    }
    Some((*features.first()?, *features.get(1)?))
}

/// The token of `input` nearest to `(x, y)` among the first `among` (crops left out).
fn nearest_token(input: &StepInput, among: usize, x: f32, y: f32) -> Option<usize> {
    input.objects[..among.min(input.objects.len())]
        .iter()
        .enumerate()
        .filter_map(|(i, f)| token_xy(f).map(|(tx, ty)| (i, libm::hypotf(tx - x, ty - y))))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

/// The pointer head's targets of a primitive ([`HeadKind::Pointer`]): per pose, the token it
/// points at, the offset bins from that token's position (clamped to ±`offset_range`) and the
/// heading bin (the pick's own, the place's turn from it, as [`primitive_bins`]). The pick points
/// at the scene token (the first `scene_tokens`) nearest to its pose, the object under it; the
/// place at the token nearest to its pose among the scene's and the prompt images' objects.
/// `None` where the input has no token with a position.
pub fn pointer_targets(cfg: &IstarConfig, p: &PickPlace, input: &StepInput, scene_tokens: usize) -> Option<Vec<u32>> {
    let range = (-cfg.offset_range, cfg.offset_range);
    let turn = wrap(p.place.yaw - p.pick.yaw);
    let mut out = Vec::with_capacity(8);
    for (pose, among, heading) in [(p.pick, scene_tokens, wrap(p.pick.yaw)), (p.place, input.objects.len(), turn)] {
        let t = nearest_token(input, among, pose.x, pose.y)?;
        let (tx, ty) = token_xy(&input.objects[t])?;
        out.extend([
            t as u32,
            to_bin(pose.x - tx, range, cfg.offset_bins),
            to_bin(pose.y - ty, range, cfg.offset_bins),
            to_bin(heading, (-PI, PI), cfg.rot_bins),
        ]);
    }
    Some(out)
}

/// The primitive that the pointer head's most likely parts `[token, dx, dy, heading]` per pose
/// stand for on `input`: each token's position plus its offset's bin centre (the inverse of
/// [`pointer_targets`], up to a bin). An error names a part that points at a crop or past the
/// tokens.
pub fn primitive_of_pointer(cfg: &IstarConfig, parts: &[u32], input: &StepInput) -> Result<PickPlace, String> {
    let [pt, pdx, pdy, pr, lt, ldx, ldy, lr] =
        <[u32; 8]>::try_from(parts).map_err(|_| format!("the pointer head gave {} parts, expected 8", parts.len()))?;
    let range = (-cfg.offset_range, cfg.offset_range);
    let at = |t: u32, what: &str| {
        input
            .objects
            .get(t as usize)
            .and_then(|f| token_xy(f))
            .ok_or_else(|| format!("the {what} pose points at token {t}, which has no position"))
    };
    let (px, py) = at(pt, "pick")?;
    let (lx, ly) = at(lt, "place")?;
    let pick = TablePose {
        x: px + of_bin(pdx, range, cfg.offset_bins),
        y: py + of_bin(pdy, range, cfg.offset_bins),
        yaw: of_bin(pr, (-PI, PI), cfg.rot_bins),
    };
    let place = TablePose {
        x: lx + of_bin(ldx, range, cfg.offset_bins),
        y: ly + of_bin(ldy, range, cfg.offset_bins),
        yaw: pick.yaw + of_bin(lr, (-PI, PI), cfg.rot_bins),
    };
    Ok(PickPlace { pick, place })
}

fn word(vocab: &Vocab, w: &str) -> PromptToken {
    PromptToken::Word(vocab.id(w).expect("the subtask words are in the suite's vocabulary"))
}

/// The subtask a goal stands for, as the words the structure and subprompt losses align to:
/// "put {o} into {b}", or for a pose goal "restore {o}" (back to its start pose), "rotate {o}"
/// (same place, new heading) or "move {o}".
pub fn goal_subprompt(vocab: &Vocab, task: &VimaInstance, goal: &Goal, obs: &Observation) -> Option<Vec<PromptToken>> {
    let o = PromptToken::Object(slot_of(obs, goal.object())?);
    Some(match *goal {
        Goal::Inside { base, .. } => vec![word(vocab, "put"), o, word(vocab, "into"), PromptToken::Object(slot_of(obs, base)?)],
        Goal::At { object, placement, .. } => {
            let (_, start) = task.scene.objects.get(object.0 as usize)?;
            let moved = libm::hypotf(placement.x - start.x, placement.y - start.y) >= POSE_TOLERANCE;
            let turned = libm::fabsf(wrap(placement.yaw - start.yaw)) >= YAW_TOLERANCE;
            let verb = match (moved, turned) {
                (false, false) => "restore",
                (false, true) => "rotate",
                (true, _) => "move",
            };
            vec![word(vocab, verb), o]
        }
    })
}

/// The canonical subtask list of a task (the `subs` baseline's extra prompt): every goal's
/// subtask, stage by stage, "then" between stages; `None` if it does not fit a prompt.
pub fn subtask_list(vocab: &Vocab, task: &VimaInstance, obs: &Observation) -> Option<Vec<PromptToken>> {
    let mut out = Vec::new();
    for (k, stage) in task.stages.iter().enumerate() {
        if k > 0 {
            out.push(word(vocab, "then"));
        }
        for g in &stage.goals {
            out.extend(goal_subprompt(vocab, task, g, obs)?);
        }
    }
    (out.len() <= VIMA_MAX_PROMPT).then_some(out)
}

/// The shape and colour an object token shows (`None` if its one-hots are not set): what the
/// tests read to check that training never shows a held-out object.
pub fn token_shape_colour(features: &[f32]) -> Option<(Shape, Colour)> {
    let shapes = features.get(10..10 + Shape::EVERY.len())?;
    let colours = features.get(10 + Shape::EVERY.len()..10 + Shape::EVERY.len() + Colour::EVERY.len())?;
    let s = shapes.iter().position(|v| *v == 1.0)?;
    let c = colours.iter().position(|v| *v == 1.0)?;
    Some((Shape::EVERY[s], Colour::EVERY[c]))
}
