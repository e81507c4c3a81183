//! The closed vocabulary, built from the task suite's prompt and subprompt templates, and
//! the encoding of prompts into model tokens. Free text is parsed too ("put the red cube
//! into the container", or as people type it: "place a red block in the box", through
//! [`crate::data::lexicon`]): object phrases become references to the scene's objects, and a
//! word outside the vocabulary and the lexicon is reported (which word, where, and the
//! nearest known word), never dropped.
use crate::data::lexicon::{self, Piece};
use crate::model::PromptToken;
use crate::prelude::*;
use crate::robot::observation::Observation;
use crate::sim::object::{object_name, Colour, Shape};
use crate::sim::prompt::{Prompt, PromptPart};
use crate::sim::tasks::SUBTASK_TEMPLATES;
use core::fmt;

/// Words of the goal prompts that the subtask templates do not already have.
const GOAL_WORDS: &[&str] = &["and", "them", "close"];

/// Words of the relational family's goals ([`crate::sim::tasks::Relation`]) that the suite's
/// do not have: [`Vocab::relational`] appends them to [`Vocab::suite`], so the suite's words
/// keep their ids and the suite's models read every suite prompt as before.
pub const RELATION_WORDS: &[&str] =
    &["every", "object", "that", "are", "not", "red", "green", "blue", "yellow", "purple", "orange", "cyan", "white", "cubes", "cylinders"];

/// Why a prompt could not be encoded.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PromptError {
    /// A word the model does not know, at this word position (0-based), and the known word
    /// nearest to it, if one is near.
    UnknownWord { word: String, position: usize, suggestion: Option<String> },
    /// An object phrase that names nothing in the scene; `scene` lists the names it has (empty
    /// where the caller does not know them).
    UnknownObject { phrase: String, position: usize, scene: Vec<String> },
    /// An object phrase that fits several objects of the scene (listed).
    Ambiguous { phrase: String, position: usize, matches: Vec<String> },
    /// The prompt has no words.
    Empty,
}

impl fmt::Display for PromptError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PromptError::UnknownWord { word, position, suggestion } => {
                write!(f, "unknown word '{word}' at position {} of the prompt", position + 1)?;
                match suggestion {
                    Some(s) => write!(f, " (did you mean '{s}'?)"),
                    None => Ok(()),
                }
            }
            PromptError::UnknownObject { phrase, position, scene } => {
                write!(f, "'{phrase}' (at word {}) names no object in the scene", position + 1)?;
                if !scene.is_empty() {
                    write!(f, "; it has {}", scene.join(", "))?;
                }
                Ok(())
            }
            PromptError::Ambiguous { phrase, position, matches } => {
                write!(f, "'{phrase}' (at word {}) could be {}: name its colour", position + 1, matches.join(" or "))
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

    /// The suite's words, then the relational family's ([`RELATION_WORDS`]): what a model
    /// trained on relational goals embeds (`istar train --variants every-colour,...`).
    pub fn relational() -> Vocab {
        let suite = Vocab::suite();
        Vocab::from_words(suite.words.iter().map(String::as_str).chain(RELATION_WORDS.iter().copied()))
    }

    /// The words a model with `vocab_size` word embeddings knows: the first `vocab_size` of
    /// [`Vocab::relational`]. A suite model refuses a relational goal's words as unknown.
    pub fn for_model(vocab_size: usize) -> Vocab {
        let mut v = Vocab::relational();
        v.words.truncate(vocab_size);
        v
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
                PromptPart::Word(w) => self.id(w).map(PromptToken::Word).ok_or_else(|| PromptError::UnknownWord {
                    word: w.clone(),
                    position: i,
                    suggestion: None,
                }),
                PromptPart::Object(id) => obs
                    .overhead
                    .iter()
                    .position(|t| t.slot == id.0)
                    .map(PromptToken::Object)
                    .ok_or_else(|| PromptError::UnknownObject { phrase: format!("object {}", id.0), position: i, scene: Vec::new() }),
            })
            .collect()
    }

    /// Parses free text: [`lexicon::normalise`] maps it onto the templates' words and object
    /// phrases, and each phrase ("the red cube", "the box", "a blue block") must name exactly
    /// one object of the scene. Every other word must be in the vocabulary.
    pub fn parse(&self, text: &str, obs: &Observation) -> Result<Vec<PromptToken>, PromptError> {
        let pieces = lexicon::normalise(text);
        if pieces.is_empty() {
            return Err(PromptError::Empty);
        }
        let names = || obs.overhead.iter().filter(|t| t.shape != Shape::Liquid).map(|t| object_name(t.shape, t.colour)).collect::<Vec<_>>();
        let mut out = Vec::with_capacity(pieces.len());
        for (k, p) in pieces.iter().enumerate() {
            match &p.piece {
                Piece::Word(w) => match self.id(w) {
                    Some(id) => out.push(PromptToken::Word(id)),
                    None => {
                        // "the red banana": a colour before a word that names no shape of the
                        // suite is an object the scene does not have.
                        if let (Some(_), Some(Piece::Word(n))) = (Colour::from_adjective(w), pieces.get(k + 1).map(|q| &q.piece)) {
                            let phrase = format!("{w} {n}");
                            return Err(PromptError::UnknownObject { phrase, position: p.position, scene: names() });
                        }
                        return Err(PromptError::UnknownWord { suggestion: self.nearest(w), word: w.clone(), position: p.position });
                    }
                },
                Piece::Object { noun, colour, phrase } => {
                    let (noun, colour, phrase) = (*noun, *colour, phrase.clone());
                    let fits: Vec<usize> = (0..obs.overhead.len())
                        .filter(|&s| noun.fits(obs.overhead[s].shape) && colour.is_none_or(|c| c == obs.overhead[s].colour))
                        .collect();
                    match fits.as_slice() {
                        [s] => out.push(PromptToken::Object(*s)),
                        [] => return Err(PromptError::UnknownObject { phrase, position: p.position, scene: names() }),
                        _ => {
                            let matches = fits.iter().map(|&s| object_name(obs.overhead[s].shape, obs.overhead[s].colour)).collect();
                            return Err(PromptError::Ambiguous { phrase, position: p.position, matches });
                        }
                    }
                }
            }
        }
        Ok(out)
    }

    /// The known word nearest to `word` (vocabulary and lexicon), if within a third of its
    /// length in edits (a swap of two neighbours is one edit: "teh" is "the").
    #[cfg(feature = "suggest")]
    pub fn nearest(&self, word: &str) -> Option<String> {
        let own: Vec<&str> = self.words.iter().map(String::as_str).collect();
        let limit = (word.chars().count() / 3).max(1);
        lexicon::known_words(&own)
            .into_iter()
            .map(|w| (strsim::osa_distance(word, &w), w))
            .filter(|(d, _)| *d <= limit)
            .min_by_key(|(d, _)| *d)
            .map(|(_, w)| w)
    }

    /// Without the `suggest` feature (bare no_std builds), no suggestion.
    #[cfg(not(feature = "suggest"))]
    pub fn nearest(&self, _word: &str) -> Option<String> {
        None
    }
}
