//! The closed vocabulary, built from the task suite's prompt and subprompt templates, and
//! the encoding of prompts into model tokens. Free text is parsed too ("put the red cube
//! into the container"): object phrases become references to the scene's objects, and a
//! word outside the vocabulary is reported (which word, where), never dropped.
use crate::model::PromptToken;
use crate::prelude::*;
use crate::robot::observation::Observation;
use crate::sim::object::{Colour, Shape};
use crate::sim::prompt::{Prompt, PromptPart};
use crate::sim::tasks::SUBTASK_TEMPLATES;
use core::fmt;

/// Words of the goal prompts that the subtask templates do not already have.
const GOAL_WORDS: &[&str] = &["and", "them", "close"];

/// Why a prompt could not be encoded.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PromptError {
    /// A word the model does not know, at this word position (0-based).
    UnknownWord { word: String, position: usize },
    /// An object phrase that names nothing in the scene.
    UnknownObject { phrase: String, position: usize },
    /// The prompt has no words.
    Empty,
}

impl fmt::Display for PromptError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PromptError::UnknownWord { word, position } => {
                write!(f, "unknown word '{word}' at position {} of the prompt", position + 1)
            }
            PromptError::UnknownObject { phrase, position } => {
                write!(f, "'{phrase}' (at word {}) names no object in the scene", position + 1)
            }
            PromptError::Empty => write!(f, "the prompt is empty"),
        }
    }
}

impl core::error::Error for PromptError {}

/// The closed vocabulary: word ↔ id.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Vocab {
    words: Vec<String>,
}

impl Default for Vocab {
    fn default() -> Self {
        Self::suite()
    }
}

impl Vocab {
    /// The vocabulary of the real-world suite's templates (object slots excluded).
    pub fn suite() -> Vocab {
        let mut words: Vec<String> = Vec::new();
        let templates = SUBTASK_TEMPLATES.iter().copied().chain(GOAL_WORDS.iter().copied());
        for t in templates {
            for w in t.split_whitespace().filter(|w| !w.starts_with('{')) {
                if !words.iter().any(|x| x == w) {
                    words.push(w.to_string());
                }
            }
        }
        Vocab { words }
    }

    /// A vocabulary of these words, in first-seen order, each once.
    pub fn from_words<'a>(words: impl IntoIterator<Item = &'a str>) -> Vocab {
        let mut out: Vec<String> = Vec::new();
        for w in words {
            if !out.iter().any(|x| x == w) {
                out.push(w.to_string());
            }
        }
        Vocab { words: out }
    }

    pub fn len(&self) -> usize {
        self.words.len()
    }

    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    pub fn id(&self, word: &str) -> Option<u32> {
        self.words.iter().position(|w| w == word).map(|i| i as u32)
    }

    pub fn word(&self, id: u32) -> Option<&str> {
        self.words.get(id as usize).map(String::as_str)
    }

    /// Encodes a structured prompt; object references become slot references (the slot of
    /// an object is its index among the observation's overhead tokens).
    pub fn encode(&self, prompt: &Prompt, obs: &Observation) -> Result<Vec<PromptToken>, PromptError> {
        if prompt.parts.is_empty() {
            return Err(PromptError::Empty);
        }
        prompt
            .parts
            .iter()
            .enumerate()
            .map(|(i, p)| match p {
                PromptPart::Word(w) => self.id(w).map(PromptToken::Word).ok_or(PromptError::UnknownWord { word: w.clone(), position: i }),
                PromptPart::Object(id) => obs
                    .overhead
                    .iter()
                    .position(|t| t.slot == id.0)
                    .map(PromptToken::Object)
                    .ok_or(PromptError::UnknownObject { phrase: format!("object {}", id.0), position: i }),
            })
            .collect()
    }

    /// Parses free text. "the <colour> <shape>", "the container", "the lid", "the cup"
    /// name objects of the scene; every other word must be in the vocabulary.
    pub fn parse(&self, text: &str, obs: &Observation) -> Result<Vec<PromptToken>, PromptError> {
        let lower = text.to_lowercase();
        let words: Vec<&str> =
            lower.split_whitespace().map(|w| w.trim_matches(|c: char| !c.is_alphanumeric())).filter(|w| !w.is_empty()).collect();
        if words.is_empty() {
            return Err(PromptError::Empty);
        }
        let mut out = Vec::new();
        let mut i = 0;
        while i < words.len() {
            let colour = words.get(i + 1).and_then(|w| Colour::from_adjective(w));
            let (shape, len) = match colour {
                Some(_) => (words.get(i + 2).and_then(|w| Shape::from_noun(w)), 3),
                None => (words.get(i + 1).and_then(|w| Shape::from_noun(w)), 2),
            };
            // "the liquid" is the pour templates' own words, never an object reference: a
            // task's prompt encodes it so, and a typed prompt must give the same tokens.
            if words[i] == "the" && shape.is_some_and(|s| s != Shape::Liquid) {
                let phrase = words[i..(i + len).min(words.len())].join(" ");
                let slot = obs.overhead.iter().position(|t| Some(t.shape) == shape && colour.is_none_or(|c| c == t.colour));
                match slot {
                    Some(s) => out.push(PromptToken::Object(s)),
                    None => return Err(PromptError::UnknownObject { phrase, position: i }),
                }
                i += len;
                continue;
            }
            match self.id(words[i]) {
                Some(id) => out.push(PromptToken::Word(id)),
                None => return Err(PromptError::UnknownWord { word: words[i].to_string(), position: i }),
            }
            i += 1;
        }
        Ok(out)
    }
}
