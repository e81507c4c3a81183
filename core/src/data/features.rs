//! Observation → model input: one feature vector per object token, proprioception, and the
//! model configuration that matches them.
use crate::data::vocab::{PromptError, Vocab};
use crate::model::{IstarConfig, Method, PromptToken, StepInput};
use crate::prelude::*;
use crate::robot::chunk::{Action, ACTION_DIM, CHUNK_LEN};
use crate::robot::observation::{ObjectToken, Observation};
use crate::robot::tool::tcp_of_flange;
use crate::robot::ur3::Ur3;
use crate::sim::object::{Colour, Shape};
use crate::sim::prompt::Prompt;

/// Features per object: position (3, first: the graph's edges read it), orientation
/// quaternion (4), size (3), shape one-hot (7), colour one-hot (10), seen by the wrist
/// camera (1), position in the gripper frame (3, zero when not seen), and the offset from the
/// tool centre point to the object in the base frame, in decimetres (3): the quantity a
/// reaching motion is proportional to.
pub const OBJ_FEAT_DIM: usize = 3 + 4 + 3 + Shape::ALL.len() + Colour::ALL.len() + 1 + 3 + 3;
/// Object slots the models take (the suite's scenes have at most 8 tokens).
pub const MAX_OBJECTS: usize = 10;

/// Model size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelSize {
    /// ≈ 2M parameters for the goal-only policy (VIMA-Small-like).
    Small,
    /// ≈ 4.5M for the goal-only policy (VIMA-Large-like).
    Large,
    /// A few hundred thousand parameters: for tests and quick runs.
    Tiny,
    /// Small's depth at two thirds of its width (d_model 128): the training budget's trade.
    Narrow,
}

impl ModelSize {
    pub const ALL: [ModelSize; 4] = [ModelSize::Small, ModelSize::Large, ModelSize::Tiny, ModelSize::Narrow];
    pub fn name(self) -> &'static str {
        match self {
            ModelSize::Small => "small",
            ModelSize::Large => "large",
            ModelSize::Tiny => "tiny",
            ModelSize::Narrow => "narrow",
        }
    }
}

impl core::str::FromStr for ModelSize {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        ModelSize::ALL
            .iter()
            .copied()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown size '{s}' (known: small, large, tiny, narrow)"))
    }
}

/// Proprioception: six joint angles, gripper width, and the tool centre point computed from
/// the joints (position, and orientation as the first two columns of its rotation matrix), as
/// a UR controller reports `actual_TCP_pose` next to `actual_q`.
pub const PROPRIO_DIM: usize = 7 + 3 + 6;

/// Subprompt length S of the suite: its longest subprompt ("pour the liquid from {0} into
/// {1}") has 7 tokens.
pub const SUBPROMPT_LEN: usize = 8;

/// What a chunk head regresses: translations in decimetres (a chunk moves up to 25 cm),
/// rotations in radians times the model's `rot_scale` (a chunk turns up to 2 rad), the gripper
/// as is. Larger targets sat behind the head's final LayerNorm out of the optimizer's reach for
/// most of a run: centimetres did for translations. Recorded targets ([`chunk_target`]) are in
/// the units of `rot_scale` 1; the model scales them by its own ([`IstarConfig::rot_scale`]).
pub fn action_scale(rot_scale: f32) -> [f32; ACTION_DIM] {
    core::array::from_fn(|i| match i {
        _ if ROT_DIMS.contains(&i) => rot_scale,
        _ if i == ACTION_DIM - 1 => 1.0,
        _ => 10.0,
    })
}

/// The rotation dimensions of an action ([`Action::to_array`]: translation, rotation vector,
/// gripper).
pub const ROT_DIMS: core::ops::Range<usize> = 3..6;

/// Per dimension of an action of `action_dim` values: the factor from a recorded target
/// ([`chunk_target`], rotations in radians) to what a head of `rot_scale` regresses, and the
/// weight of the dimension's error in the L1 loss ([`IstarConfig::w_rot`] on rotations).
pub fn chunk_dims(action_dim: usize, rot_scale: f32, w_rot: f64) -> (Vec<f32>, Vec<f32>) {
    let on_rot = |i: &usize, v: f32| if ROT_DIMS.contains(i) { v } else { 1.0 };
    let dims = 0..action_dim;
    (dims.clone().map(|i| on_rot(&i, rot_scale)).collect(), dims.map(|i| on_rot(&i, w_rot as f32)).collect())
}

/// The rotation scale of the models `istar train` builds by default ([`IstarConfig::rot_scale`],
/// `istar train --rot-scale`): radians. In deci-radians (10, the earlier default) a pour's
/// 1–2 rad turns are 10–20 units, likely out of reach of the head's final LayerNorm: the
/// full-suite models trained so never turned at all (`docs/results/realworld-phases5-notes.md`).
pub const ROT_SCALE: f32 = 1.0;

/// The model configuration for the real-world suite.
pub fn suite_config(method: Method, size: ModelSize) -> IstarConfig {
    let base = match size {
        ModelSize::Small => IstarConfig::small(method),
        ModelSize::Large => IstarConfig::large(method),
        ModelSize::Narrow => IstarConfig::narrow(method),
        ModelSize::Tiny => IstarConfig::tiny(method).with_d_model(48).with_n_layers(2).with_max_prompt_len(32).with_head_hidden(64),
    };
    base.with_vocab_size(Vocab::suite().len())
        .with_obj_feat_dim(OBJ_FEAT_DIM)
        .with_max_objects(MAX_OBJECTS)
        .with_proprio_dim(PROPRIO_DIM)
        .with_subprompt_len(SUBPROMPT_LEN)
        .with_chunk_len(CHUNK_LEN)
        .with_action_dim(ACTION_DIM)
        .with_rot_scale(ROT_SCALE)
}

/// The proprioception vector of an observation ([`PROPRIO_DIM`] values).
pub fn proprio(obs: &Observation) -> Vec<f32> {
    let q = obs.joints.map(f64::from);
    let tcp = tcp_of_flange(&Ur3::new().fk(&q));
    let r = tcp.rotation.to_rotation_matrix();
    let m = r.matrix();
    let mut p = obs.proprio().to_vec();
    p.extend(tcp.translation.vector.iter().map(|v| *v as f32));
    for c in 0..2 {
        for row in 0..3 {
            p.push(m[(row, c)] as f32);
        }
    }
    p
}

/// An action chunk as the model's (scaled, flat) target: the motion *accumulated* from the start
/// of the chunk to each action (translation and rotation vectors summed), and the gripper
/// command as is. Per 40 ms increments are under a millimetre; accumulated they reach the
/// chunk's whole motion (up to ~10 cm), a signal the L1 loss can see.
pub fn chunk_target(actions: &[Action]) -> Vec<f32> {
    let scale = action_scale(1.0);
    let mut acc = [0.0f32; ACTION_DIM];
    actions
        .iter()
        .flat_map(|a| {
            let v = a.to_array();
            for i in 0..ACTION_DIM - 1 {
                acc[i] += v[i];
            }
            acc[ACTION_DIM - 1] = v[ACTION_DIM - 1];
            core::array::from_fn::<f32, ACTION_DIM, _>(|i| acc[i] * scale[i])
        })
        .collect()
}

/// Where the predicted gripper command is cut into open (0) and closed (1) at execution, as
/// OpenVLA-OFT does: the expert only ever commands the two, and a regressed value between them
/// would leave the fingers half shut.
pub const GRIPPER_THRESHOLD: f32 = 0.5;

/// The model's (scaled, flat, accumulated) chunk output as actions: the inverse of
/// [`chunk_target`] for a model whose rotations are scaled by `rot_scale`
/// ([`IstarConfig::rot_scale`]), with the gripper command made binary at [`GRIPPER_THRESHOLD`].
pub fn chunk_actions(flat: &[f32], rot_scale: f32) -> Vec<Action> {
    let scale = action_scale(rot_scale);
    let mut prev = [0.0f32; ACTION_DIM];
    flat.chunks_exact(ACTION_DIM)
        .map(|c| {
            let cur: [f32; ACTION_DIM] = core::array::from_fn(|i| c[i] / scale[i]);
            let mut v: [f32; ACTION_DIM] = core::array::from_fn(|i| cur[i] - prev[i]);
            v[ACTION_DIM - 1] = if cur[ACTION_DIM - 1] >= GRIPPER_THRESHOLD { 1.0 } else { 0.0 };
            prev = cur;
            Action::from_array(v)
        })
        .collect()
}

/// The feature vector of one object token; `tcp` is the tool centre point's position.
pub fn object_features(t: &ObjectToken, wrist: Option<&ObjectToken>, tcp: [f32; 3]) -> Vec<f32> {
    let mut f = Vec::with_capacity(OBJ_FEAT_DIM);
    f.extend_from_slice(&t.position);
    f.extend_from_slice(&t.orientation);
    f.extend_from_slice(&t.size);
    f.extend(Shape::ALL.iter().map(|s| if *s == t.shape { 1.0 } else { 0.0 }));
    f.extend(Colour::ALL.iter().map(|c| if *c == t.colour { 1.0 } else { 0.0 }));
    match wrist {
        Some(w) => {
            f.push(1.0);
            f.extend_from_slice(&w.position);
        }
        None => f.extend_from_slice(&[0.0; 4]),
    }
    f.extend((0..3).map(|i| 10.0 * (t.position[i] - tcp[i])));
    f
}

/// The model's input for one observation and an already encoded prompt.
pub fn step_input(obs: &Observation, prompt: Vec<PromptToken>) -> StepInput {
    let proprio = proprio(obs);
    let tcp = [proprio[7], proprio[8], proprio[9]];
    let objects = obs.overhead.iter().map(|t| object_features(t, obs.wrist.iter().find(|w| w.slot == t.slot), tcp)).collect();
    StepInput { prompt, objects, proprio }
}

/// Encodes a structured prompt against an observation and builds the step input.
pub fn encode(vocab: &Vocab, prompt: &Prompt, obs: &Observation) -> Result<StepInput, PromptError> {
    Ok(step_input(obs, vocab.encode(prompt, obs)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunk_targets_accumulate_motion_and_convert_back() {
        let actions: Vec<Action> = (0..CHUNK_LEN)
            .map(|k| Action { dpos: [0.002, -0.001 * k as f32, 0.0], drot: [0.0, 0.0, 0.01], gripper: if k < 10 { 0.0 } else { 1.0 } })
            .collect();
        let t = chunk_target(&actions);
        assert_eq!(t.len(), CHUNK_LEN * ACTION_DIM);
        // The last action's target is the whole chunk's motion: 25 × 2 mm = 5 cm = 0.5 units.
        assert!((t[(CHUNK_LEN - 1) * ACTION_DIM] - 0.5).abs() < 1e-5, "{}", t[(CHUNK_LEN - 1) * ACTION_DIM]);
        assert_eq!(t[(CHUNK_LEN - 1) * ACTION_DIM + 6], 1.0, "the gripper is a command, not accumulated");
        for (a, b) in chunk_actions(&t, 1.0).iter().zip(&actions) {
            for (x, y) in a.to_array().iter().zip(b.to_array()) {
                assert!((x - y).abs() < 1e-5, "{a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn the_executed_gripper_command_is_binary() {
        let mut t = chunk_target(&[Action { dpos: [0.0; 3], drot: [0.0; 3], gripper: 0.0 }; CHUNK_LEN]);
        for (k, g) in [0.49f32, 0.5, 0.97, -0.2, 0.1, 1.3].into_iter().enumerate() {
            t[k * ACTION_DIM + ACTION_DIM - 1] = g;
        }
        let got: Vec<f32> = chunk_actions(&t, 1.0).iter().take(6).map(|a| a.gripper).collect();
        assert_eq!(got, [0.0, 1.0, 1.0, 0.0, 0.0, 1.0]);
    }

    /// A model file keeps the rotation scale it was trained with: one written before the field
    /// read deci-radians, so its output of 10 is a turn of 1 rad; a model of scale 1 turns 10 rad.
    #[test]
    fn rotations_are_read_at_the_scale_the_model_was_trained_with() {
        let mut json = serde_json::to_value(suite_config(Method::Goal, ModelSize::Tiny).with_rot_scale(1.0)).unwrap();
        assert_eq!(json["rot_scale"], serde_json::json!(1.0));
        json.as_object_mut().unwrap().remove("rot_scale");
        let old = IstarConfig::from_json(json.to_string().as_bytes()).unwrap();
        assert_eq!(old.rot_scale, 10.0);
        let mut t = vec![0.0f32; CHUNK_LEN * ACTION_DIM];
        t[5] = 10.0; // the first action's accumulated turn about z
        assert!((chunk_actions(&t, old.rot_scale)[0].drot[2] - 1.0).abs() < 1e-6);
        assert!((chunk_actions(&t, 1.0)[0].drot[2] - 10.0).abs() < 1e-6);
    }
}
