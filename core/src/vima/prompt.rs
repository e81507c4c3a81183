//! VIMA's multimodal prompts: words interleaved with object images and scene images.
//!
//! VIMA-Bench renders each `{placeholder}` of a template as an image: a crop of one object
//! (`{dragged_obj}`, `{base_obj}`) or a whole scene (`{scene}`, `{frame_1}`). Here a crop is
//! either a reference to an object of the scene (as in `sim::prompt`, which the model embeds
//! from the object's token) or the description of an object shown only in the prompt, and a
//! scene image is an [`Arrangement`]: the objects it shows with their poses, which a model
//! embeds as object tokens without a camera in between.
use crate::prelude::*;
use crate::sim::object::{ObjectDesc, ObjectId};
use crate::sim::prompt::{Prompt, PromptPart};
use crate::sim::world::{Placement, World};
use serde::{Deserialize, Serialize};

/// One object of a scene image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Shown {
    pub desc: ObjectDesc,
    pub placement: Placement,
}

/// A scene image: the objects it shows and where.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct Arrangement {
    pub objects: Vec<Shown>,
}

/// One element of a multimodal prompt.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    Word(String),
    /// A crop of an object of the scene.
    Object(ObjectId),
    /// A crop of an object that the scene need not contain (an example in the prompt).
    Look(ObjectDesc),
    /// A scene image: an index into [`MultiPrompt::scenes`].
    Scene(usize),
}

/// A prompt with its scene images.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct MultiPrompt {
    pub parts: Vec<Part>,
    pub scenes: Vec<Arrangement>,
}

/// What fills the `{k}` slots of a template.
#[derive(Clone, Debug)]
pub enum Slot {
    Object(ObjectId),
    Look(ObjectDesc),
    Scene(Arrangement),
}

impl MultiPrompt {
    /// Builds a prompt from a template whose `{0}`, `{1}`, … stand for `slots`; scene slots
    /// are numbered in [`MultiPrompt::scenes`] in the order they first appear.
    pub fn from_template(template: &str, slots: &[Slot]) -> MultiPrompt {
        let mut p = MultiPrompt::default();
        let mut scene_of: Vec<Option<usize>> = vec![None; slots.len()];
        for w in template.split_whitespace() {
            let slot = w.strip_prefix('{').and_then(|r| r.strip_suffix('}')).and_then(|n| n.parse::<usize>().ok());
            match slot.and_then(|i| slots.get(i).map(|s| (i, s))) {
                Some((_, Slot::Object(id))) => p.parts.push(Part::Object(*id)),
                Some((_, Slot::Look(d))) => p.parts.push(Part::Look(d.clone())),
                Some((i, Slot::Scene(a))) => {
                    let k = match scene_of[i] {
                        Some(k) => k,
                        None => {
                            p.scenes.push(a.clone());
                            scene_of[i] = Some(p.scenes.len() - 1);
                            p.scenes.len() - 1
                        }
                    };
                    p.parts.push(Part::Scene(k));
                }
                None => p.parts.push(Part::Word(w.to_string())),
            }
        }
        p
    }

    /// The prompt as text: objects of the scene named as the scene names them, prompt-only
    /// objects in brackets, scene images as `[scene k]`.
    pub fn text(&self, world: &World) -> String {
        let words: Vec<String> = self
            .parts
            .iter()
            .map(|p| match p {
                Part::Word(w) => w.clone(),
                Part::Object(id) => world.body(*id).map(|b| b.desc.name()).unwrap_or_else(|| "{?}".to_string()),
                Part::Look(d) => format!("[{}]", d.name().trim_start_matches("the ")),
                Part::Scene(k) => format!("[scene {k}]"),
            })
            .collect();
        words.join(" ")
    }

    /// The words and scene-object references only, as the real-world suite's [`Prompt`]
    /// (prompt-only crops and scene images become the words `<object>` and `<scene>`).
    pub fn to_prompt(&self) -> Prompt {
        let parts = self
            .parts
            .iter()
            .map(|p| match p {
                Part::Word(w) => PromptPart::Word(w.clone()),
                Part::Object(id) => PromptPart::Object(*id),
                Part::Look(_) => PromptPart::Word("<object>".to_string()),
                Part::Scene(_) => PromptPart::Word("<scene>".to_string()),
            })
            .collect();
        Prompt { parts }
    }

    /// The words of the prompt, in order (no images).
    pub fn words(&self) -> impl Iterator<Item = &str> + '_ {
        self.parts.iter().filter_map(|p| match p {
            Part::Word(w) => Some(w.as_str()),
            _ => None,
        })
    }

    /// Every object description the prompt shows: prompt-only crops and the objects of its
    /// scene images (not the scene objects it refers to by id).
    pub fn shown(&self) -> impl Iterator<Item = &ObjectDesc> + '_ {
        let looks = self.parts.iter().filter_map(|p| match p {
            Part::Look(d) => Some(d),
            _ => None,
        });
        looks.chain(self.scenes.iter().flat_map(|a| a.objects.iter().map(|s| &s.desc)))
    }
}
