//! Multimodal prompts in the VIMA sense: words interleaved with references to
//! objects of the scene ("put {the red cube} into {the container}").
use crate::prelude::*;
use crate::sim::object::ObjectId;
use crate::sim::world::World;
use serde::{Deserialize, Serialize};

/// One element of a prompt.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PromptPart {
    Word(String),
    /// A reference to an object; the model embeds it from the object's token.
    Object(ObjectId),
}

/// A goal prompt or a subprompt.
#[derive(Clone, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Prompt {
    pub parts: Vec<PromptPart>,
}

impl Prompt {
    /// Builds a prompt from a template in which `{0}`, `{1}`, … stand for `objects`.
    pub fn from_template(template: &str, objects: &[ObjectId]) -> Prompt {
        let mut parts = Vec::new();
        for w in template.split_whitespace() {
            let slot = w.strip_prefix('{').and_then(|r| r.strip_suffix('}')).and_then(|n| n.parse::<usize>().ok());
            match slot.and_then(|i| objects.get(i)) {
                Some(id) => parts.push(PromptPart::Object(*id)),
                None => parts.push(PromptPart::Word(w.to_string())),
            }
        }
        Prompt { parts }
    }

    /// The prompt as text, objects named as the scene names them.
    pub fn text(&self, world: &World) -> String {
        let words: Vec<String> = self
            .parts
            .iter()
            .map(|p| match p {
                PromptPart::Word(w) => w.clone(),
                PromptPart::Object(id) => world.body(*id).map(|b| b.desc.name()).unwrap_or_else(|| "{?}".to_string()),
            })
            .collect();
        words.join(" ")
    }

    /// The objects the prompt refers to, in order.
    pub fn objects(&self) -> impl Iterator<Item = ObjectId> + '_ {
        self.parts.iter().filter_map(|p| match p {
            PromptPart::Object(id) => Some(*id),
            PromptPart::Word(_) => None,
        })
    }
}
