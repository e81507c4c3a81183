//! A trained model as a VIMA-style policy: one query per primitive, the concept graph's state
//! carried from query to query, the primitive read from the head's most likely bins.
use crate::data::vocab::Vocab;
use crate::model::tensors::to_vec;
use crate::model::weights::{self, WeightsError};
use crate::model::{ActionPrediction, GraphState, HeadKind, IstarModel, Method, PromptToken, StepExtras};
use crate::prelude::*;
use crate::robot::observation::Observation;
use crate::robot::policy::PolicyError;
use crate::vima::episode::{VimaPolicy, VimaScene};
use crate::vima::input::{
    encode, goal_subprompt, primitive_of_bins, primitive_of_pointer, subtask_list, token_xy, vima_vocab, VIMA_FEAT_DIM,
};
use crate::vima::primitive::PickPlace;
use crate::vima::prompt::MultiPrompt;
use crate::vima::tasks::Goal;
use burn::tensor::Device;

/// A model acting on the VIMA-style suite.
pub struct ModelVimaPolicy {
    model: IstarModel,
    vocab: Vocab,
    prompt: MultiPrompt,
    subtasks: Option<Vec<PromptToken>>,
    state: Option<GraphState>,
    /// The task's goals and their subtask prompts (the same order): the read-back's candidates.
    goals: Vec<Goal>,
    candidates: Vec<Vec<PromptToken>>,
    /// The goal whose subtask the projected subprompt reads back as, at the last query
    /// (methods with a projector).
    pub read_back: Option<Goal>,
    /// A diagnostic: the true subprompt of the next query, fed to an Enc-Dec projector as
    /// teacher forcing (as in training) instead of letting it generate its tokens.
    pub teacher: Option<Vec<PromptToken>>,
}

impl ModelVimaPolicy {
    /// Wraps a model; refuses one that was not built for the suite (another action head or
    /// input size).
    pub fn new(model: IstarModel) -> Result<Self, String> {
        let cfg = &model.cfg;
        let vocab = vima_vocab();
        if !matches!(cfg.head, HeadKind::Primitive | HeadKind::Pointer)
            || cfg.obj_feat_dim != VIMA_FEAT_DIM
            || cfg.vocab_size != vocab.len()
        {
            return Err(format!(
                "this model was not trained on the VIMA-style suite (head {:?}, {} object features, vocabulary {}; the suite needs the primitive or pointer head, {VIMA_FEAT_DIM} features, vocabulary {})",
                cfg.head, cfg.obj_feat_dim, cfg.vocab_size, vocab.len()
            ));
        }
        Ok(ModelVimaPolicy {
            model,
            vocab,
            prompt: MultiPrompt::default(),
            subtasks: None,
            state: None,
            goals: Vec::new(),
            candidates: Vec::new(),
            read_back: None,
            teacher: None,
        })
    }

    /// Loads a weight file (refusing a malformed one or one of another suite).
    pub fn from_bytes(bytes: &[u8], device: &Device) -> Result<Self, String> {
        let model = weights::from_bytes(bytes, device, None).map_err(|e: WeightsError| e.to_string())?;
        Self::new(model)
    }

    pub fn method(&self) -> Method {
        self.model.cfg.method
    }

    fn query(&mut self, obs: &Observation) -> Result<PickPlace, String> {
        let input = encode(&self.vocab, &self.prompt, obs).map_err(|e| e.to_string())?;
        let subs = self.subtasks.clone().map(|s| vec![s]);
        let teacher = self.teacher.take().map(|t| vec![t]);
        let extras = StepExtras { subtasks: subs.as_deref(), teacher_subprompts: teacher.as_deref(), policy_teacher: None };
        let out = self.model.step(core::slice::from_ref(&input), self.state.take(), extras).map_err(|e| e.to_string())?;
        self.state = out.state;
        self.read_back = None;
        if let (Some(sub), false) = (&out.subprompt, self.candidates.is_empty()) {
            let (i, _) = self.model.read_back(core::slice::from_ref(&input), sub, &self.candidates).map_err(|e| e.to_string())?[0];
            self.read_back = Some(self.goals[i].clone());
        }
        let ActionPrediction::Bins(parts) = out.action else { return Err("the model has no primitive head".into()) };
        if self.model.cfg.head == HeadKind::Pointer {
            // A pointer chooses among the tokens with a position (a prompt's crop has none).
            let choices: Vec<u32> = parts
                .into_iter()
                .enumerate()
                .map(|(k, l)| match k % 4 {
                    0 => to_vec(l)
                        .iter()
                        .enumerate()
                        .filter(|(t, _)| input.objects.get(*t).and_then(|f| token_xy(f)).is_some())
                        .max_by(|a, b| a.1.total_cmp(b.1))
                        .map_or(0, |(t, _)| t as u32),
                    _ => l.argmax(1).into_scalar::<i64>() as u32,
                })
                .collect();
            return primitive_of_pointer(&self.model.cfg, &choices, &input);
        }
        let bins: Vec<u32> = parts.into_iter().map(|l| l.argmax(1).into_scalar::<i64>() as u32).collect();
        primitive_of_bins(&self.model.cfg, &bins).ok_or_else(|| format!("the head gave {} bins, expected 6", bins.len()))
    }
}

impl VimaPolicy for ModelVimaPolicy {
    /// The read-back's candidates (the task's goals) and `subs`' subtask list come from the
    /// task, as the prompt's structure would give them.
    fn reset(&mut self, prompt: &MultiPrompt, first: &Observation, scene: VimaScene<'_>) -> Result<(), PolicyError> {
        let task = scene.task;
        self.prompt = prompt.clone();
        self.state = None;
        self.subtasks = None;
        self.read_back = None;
        self.teacher = None;
        (self.goals, self.candidates) = task
            .stages
            .iter()
            .flat_map(|s| s.goals.iter())
            .filter_map(|g| Some((g.clone(), goal_subprompt(&self.vocab, task, g, first)?)))
            .unzip();
        if self.model.cfg.method == Method::Subs {
            self.subtasks = subtask_list(&self.vocab, task, first);
            if self.subtasks.is_none() {
                return Err(PolicyError("the task's subtask list does not fit a prompt".into()));
            }
        }
        Ok(())
    }

    fn act(&mut self, obs: &Observation, _scene: VimaScene<'_>) -> Result<Option<PickPlace>, PolicyError> {
        self.query(obs).map(Some).map_err(PolicyError)
    }
}
