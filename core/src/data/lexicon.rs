//! Prompts as people type them. The model's vocabulary is closed ([`crate::data::vocab`]): this
//! module maps what people write onto its words before encoding, and nothing else. Case and
//! punctuation go; articles become "the"; synonyms become the templates' words (place, move →
//! put; in, inside, to → into; box, bin → container; block → a cube or a brick; mug → cup;
//! shut → close); a few words that carry no instruction go ("please", "carefully", "then" after
//! "and"); and a few phrasings become the templates' own:
//!
//! - "put X on Y" → "stack X on Y" (and "on top of", "onto" → "on");
//! - "pour X into Y", "empty X into Y", "pour the water in X into Y" → "pour the liquid from X
//!   into Y";
//! - "open the container", "close it" → the lid; "remove the lid", "take the lid off" → "open
//!   the lid"; "put the lid on the container" → "close the lid";
//! - "it", "both", "the stack" (after a stack) → "them"; "X, then Y" → "X and Y";
//! - a relation over the objects, the relational family's goals: "every red object", "all the
//!   red things", "the red objects" → "every red object"; "the objects that are not
//!   cylinders", "everything that isn't a cylinder", "all objects except the cylinders" → "the
//!   objects that are not cylinders".
//!
//! A word that is neither in the vocabulary nor here is still refused, with its position and
//! the nearest known word. Which object a phrase names is decided against the scene by
//! [`crate::data::vocab::Vocab::parse`]: a phrase that fits no object, or several, is refused.
use crate::prelude::*;
use crate::sim::object::{Colour, Shape};

/// What an object phrase's noun allows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Noun {
    /// One shape of the suite ("cube", "container"; "box" and "bin" are containers).
    Shape(Shape),
    /// "block": a cube or a brick.
    Block,
    /// "object", "thing", "item", "piece": anything the gripper can carry.
    Thing,
}

impl Noun {
    /// Whether an object of this shape fits the noun.
    pub fn fits(self, shape: Shape) -> bool {
        match self {
            Noun::Shape(s) => s == shape,
            Noun::Block => matches!(shape, Shape::Cube | Shape::Brick),
            Noun::Thing => shape.graspable(),
        }
    }
}

/// One piece of a normalised prompt.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Piece {
    /// A word of the templates ("put", "into", "the", "liquid", ...), or a word that is not
    /// (left for the vocabulary to refuse with its position).
    Word(String),
    /// An object phrase: "the red cube", "a blue block", "the box".
    Object {
        noun: Noun,
        colour: Option<Colour>,
        /// The words as typed, for messages.
        phrase: String,
    },
}

/// A piece and the position of the typed word it starts at (0-based, over the prompt's words).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Placed {
    pub piece: Piece,
    pub position: usize,
}

/// Words that carry no instruction.
const FILLERS: &[&str] = &[
    "please",
    "kindly",
    "now",
    "carefully",
    "gently",
    "slowly",
    "just",
    "also",
    "first",
    "can",
    "could",
    "would",
    "will",
    "you",
    "up",
    "off",
    "out",
    "back",
];
const ARTICLES: &[&str] = &["the", "a", "an", "this", "that"];
/// Single words and what they stand for (a template word).
const SYNONYMS: &[(&str, &str)] = &[
    ("place", "put"),
    ("move", "put"),
    ("set", "put"),
    ("drop", "put"),
    ("insert", "put"),
    ("transfer", "put"),
    ("bring", "put"),
    ("pile", "stack"),
    ("empty", "pour"),
    ("shut", "close"),
    ("cover", "close"),
    ("uncover", "open"),
    ("remove", "open"),
    ("lift", "open"),
    ("take", "open"),
    ("in", "into"),
    ("inside", "into"),
    ("within", "into"),
    ("to", "into"),
    ("onto", "on"),
    ("atop", "on"),
    ("upon", "on"),
    ("then", "and"),
    ("it", "them"),
    ("both", "them"),
];
/// Nouns beside the shapes' own.
const NOUNS: &[(&str, Noun)] = &[
    ("box", Noun::Shape(Shape::Container)),
    ("bin", Noun::Shape(Shape::Container)),
    ("basket", Noun::Shape(Shape::Container)),
    ("bowl", Noun::Shape(Shape::Container)),
    ("tray", Noun::Shape(Shape::Container)),
    ("crate", Noun::Shape(Shape::Container)),
    ("mug", Noun::Shape(Shape::Cup)),
    ("glass", Noun::Shape(Shape::Cup)),
    ("beaker", Noun::Shape(Shape::Cup)),
    ("block", Noun::Block),
    ("object", Noun::Thing),
    ("thing", Noun::Thing),
    ("item", Noun::Thing),
    ("piece", Noun::Thing),
];
/// Words for the liquid (always the templates' "the liquid", never an object).
const LIQUID: &[&str] = &["liquid", "water", "contents", "drink", "coffee"];
/// Nouns for a stack already built: "put the stack into the box" → "put them into ...".
const STACK_NOUNS: &[&str] = &["stack", "pile", "tower"];
const COLOUR_SYNONYMS: &[(&str, Colour)] = &[("gray", Colour::Grey), ("violet", Colour::Purple)];
/// Words that make a colour and a noun for things a relation ("every red object"), not one
/// object.
const QUANTIFIERS: &[&str] = &["every", "each", "all", "any"];
/// Nouns for any graspable thing, in a relation.
const THINGS: &[&str] = &["object", "objects", "thing", "things", "item", "items"];
/// The verbs that start a clause of the templates.
const VERBS: &[&str] = &["put", "stack", "pour", "open", "close"];

fn colour_of(w: &str) -> Option<Colour> {
    Colour::from_adjective(w).or_else(|| COLOUR_SYNONYMS.iter().find(|(s, _)| *s == w).map(|(_, c)| *c))
}

fn noun_of(w: &str) -> Option<Noun> {
    Shape::from_noun(w).filter(|s| *s != Shape::Liquid).map(Noun::Shape).or_else(|| NOUNS.iter().find(|(s, _)| *s == w).map(|(_, n)| *n))
}

/// Every word this module or the templates accept, for the nearest-word suggestion.
pub fn known_words(vocab_words: &[&str]) -> Vec<String> {
    let mut out: Vec<String> = vocab_words.iter().map(|w| w.to_string()).collect();
    let extra = FILLERS
        .iter()
        .chain(ARTICLES)
        .chain(SYNONYMS.iter().map(|(w, _)| w))
        .chain(NOUNS.iter().map(|(w, _)| w))
        .chain(LIQUID)
        .chain(STACK_NOUNS)
        .chain(COLOUR_SYNONYMS.iter().map(|(w, _)| w))
        .copied()
        .chain(Shape::ALL.iter().map(|s| s.noun()))
        .chain(Colour::ALL.iter().map(|c| c.adjective()));
    for w in extra {
        if !out.iter().any(|x| x == w) {
            out.push(w.to_string());
        }
    }
    out
}

/// The prompt's words: lower case, split at white space and punctuation (an apostrophe's "s"
/// goes with it: "the cup's" is "the cup").
pub fn words(text: &str) -> Vec<String> {
    let lower = text.to_lowercase();
    lower
        .split(|c: char| c.is_whitespace() || matches!(c, ',' | '.' | ';' | ':' | '!' | '?' | '(' | ')' | '"'))
        .map(|w| {
            let w = w.strip_suffix("'s").or_else(|| w.strip_suffix("\u{2019}s")).unwrap_or(w);
            w.trim_matches(|c: char| !c.is_alphanumeric()).to_string()
        })
        .filter(|w| !w.is_empty())
        .collect()
}

/// Normalises typed text into template words and object phrases.
pub fn normalise(text: &str) -> Vec<Placed> {
    let words = words(text);
    let mut out: Vec<Placed> = Vec::new();
    let word = |w: &str, position: usize| Placed { piece: Piece::Word(w.to_string()), position };
    let mut i = 0;
    while i < words.len() {
        let w = words[i].as_str();
        // "on top of" → "on"; "in to", "inside of" → "into"; "both of them" → "them".
        if w == "on" && words.get(i + 1).map(String::as_str) == Some("top") && words.get(i + 2).map(String::as_str) == Some("of") {
            out.push(word("on", i));
            i += 3;
            continue;
        }
        if matches!(w, "in" | "inside") && matches!(words.get(i + 1).map(String::as_str), Some("to" | "of")) {
            out.push(word("into", i));
            i += 2;
            continue;
        }
        if w == "both" && words.get(i + 1).map(String::as_str) == Some("of") && words.get(i + 2).map(String::as_str) == Some("them") {
            out.push(word("them", i));
            i += 3;
            continue;
        }
        if let Some((relation, used)) = relation_at(&words, i) {
            out.extend(relation.into_iter().map(|w| word(&w, i)));
            i += used;
            continue;
        }
        // An object phrase: [article] [colour] noun; the liquid and a built stack are words.
        let article = ARTICLES.contains(&w);
        let at = i + article as usize;
        let colour = words.get(at).and_then(|c| colour_of(c)).filter(|_| words.get(at + 1).is_some_and(|n| noun_of(n).is_some()));
        let at_noun = at + colour.is_some() as usize;
        if let Some(mut noun) = words.get(at_noun).and_then(|n| noun_of(n)) {
            // "the box's lid", "the container lid": the lid.
            let mut at_noun = at_noun;
            if noun == Noun::Shape(Shape::Container) && words.get(at_noun + 1).map(String::as_str) == Some("lid") {
                noun = Noun::Shape(Shape::Lid);
                at_noun += 1;
            }
            let phrase = words[i..=at_noun].join(" ");
            out.push(Placed { piece: Piece::Object { noun, colour, phrase }, position: i });
            i = at_noun + 1;
            continue;
        }
        if words.get(at).is_some_and(|n| LIQUID.contains(&n.as_str())) {
            out.push(word("the", i));
            out.push(word("liquid", at));
            i = at + 1;
            continue;
        }
        if article && words.get(at).is_some_and(|n| STACK_NOUNS.contains(&n.as_str())) {
            out.push(word("them", i));
            i = at + 1;
            continue;
        }
        if article {
            // "the stacked objects" and the like: the templates' own "the".
            out.push(word("the", i));
            i += 1;
            continue;
        }
        if FILLERS.contains(&w) {
            i += 1;
            continue;
        }
        let canonical = SYNONYMS.iter().find(|(s, _)| *s == w).map(|(_, c)| *c).unwrap_or(w);
        out.push(word(canonical, i));
        i += 1;
    }
    rewrite(out)
}

/// A relation over the scene's objects that starts at word `i`, as the relational family's
/// words ([`crate::sim::tasks::Relation::words`]), and how many typed words it took: "every red
/// object", "all the red things", "the red objects" (a plural after a colour; "the red object"
/// stays an object phrase); "the objects that are not cylinders", "everything that is not a
/// cylinder", "every object except the cylinders", "all items other than cubes".
fn relation_at(words: &[String], i: usize) -> Option<(Vec<String>, usize)> {
    let at = |k: usize| words.get(k).map(String::as_str);
    let mut k = i;
    let quantified = at(k).is_some_and(|w| QUANTIFIERS.contains(&w));
    k += quantified as usize;
    let article = matches!(at(k), Some("the" | "a" | "an"));
    k += article as usize;
    if let Some(colour) = at(k).and_then(colour_of) {
        let thing = at(k + 1).filter(|t| THINGS.contains(t))?;
        if quantified || thing.ends_with('s') {
            let words = crate::sim::tasks::Relation::Colour { colour }.words();
            return Some((words, k + 2 - i));
        }
        return None;
    }
    let mut j = match at(k) {
        Some("everything" | "anything") => k + 1,
        Some(t) if THINGS.contains(&t) && (quantified || article) => k + 1,
        _ => return None,
    };
    j += match (at(j), at(j + 1), at(j + 2)) {
        (Some("that" | "which"), Some("are" | "is"), Some("not")) => 3,
        (Some("that" | "which"), Some("aren't" | "isn't" | "arent" | "isnt"), _) => 2,
        (Some("except" | "but"), ..) => 1,
        (Some("other"), Some("than"), _) => 2,
        _ => return None,
    };
    j += matches!(at(j), Some("the" | "a" | "an")) as usize;
    let typed = at(j)?;
    let shape = Shape::ALL.iter().copied().find(|s| s.graspable() && (typed == s.noun() || typed == crate::sim::tasks::plural(*s)))?;
    Some((crate::sim::tasks::Relation::NotShape { shape }.words(), j + 1 - i))
}

fn is_word(p: Option<&Placed>, w: &str) -> bool {
    matches!(p, Some(Placed { piece: Piece::Word(x), .. }) if x == w)
}

fn is_object(p: Option<&Placed>) -> bool {
    matches!(p, Some(Placed { piece: Piece::Object { .. }, .. }))
}

fn noun_at(p: Option<&Placed>) -> Option<Noun> {
    match p {
        Some(Placed { piece: Piece::Object { noun, .. }, .. }) => Some(*noun),
        _ => None,
    }
}

/// The pieces since the last "and".
fn clause(out: &[Placed]) -> &[Placed] {
    let start = out.iter().rposition(|q| is_word(Some(q), "and")).map_or(0, |k| k + 1);
    &out[start..]
}

fn lid_at(position: usize) -> Placed {
    Placed { piece: Piece::Object { noun: Noun::Shape(Shape::Lid), colour: None, phrase: "the lid".into() }, position }
}

/// The phrasings that become the templates' own, clause by clause.
fn rewrite(pieces: Vec<Placed>) -> Vec<Placed> {
    let mut out: Vec<Placed> = Vec::with_capacity(pieces.len() + 4);
    let mut i = 0;
    while i < pieces.len() {
        let p = &pieces[i];
        let next = pieces.get(i + 1);
        let verb = match &p.piece {
            Piece::Word(w) if VERBS.contains(&w.as_str()) => Some(w.as_str()),
            _ => None,
        };
        // A clause that follows an object without "and" ("put X into Y, close the lid").
        if verb.is_some() && is_object(out.last()) {
            out.push(Placed { piece: Piece::Word("and".into()), position: p.position });
        }
        match verb {
            // "put the lid on the container", "put the lid on" → "close the lid".
            Some("put" | "stack") if noun_at(next) == Some(Noun::Shape(Shape::Lid)) && is_word(pieces.get(i + 2), "on") => {
                out.push(Placed { piece: Piece::Word("close".into()), position: p.position });
                out.push(pieces[i + 1].clone());
                i += 3;
                if noun_at(pieces.get(i)) == Some(Noun::Shape(Shape::Container)) {
                    i += 1;
                }
                continue;
            }
            // "put X on Y" → "stack X on Y".
            Some("put") if is_object(next) && is_word(pieces.get(i + 2), "on") => {
                out.push(Placed { piece: Piece::Word("stack".into()), position: p.position });
                i += 1;
                continue;
            }
            // "open the container", "close it" → the lid.
            Some("open" | "close") if noun_at(next) == Some(Noun::Shape(Shape::Container)) || is_word(next, "them") => {
                out.push(p.clone());
                out.push(lid_at(pieces[i + 1].position));
                i += 2;
                continue;
            }
            // "pour X into Y", "pour from X" → "pour the liquid from X".
            Some("pour") if is_object(next) || is_word(next, "from") => {
                out.push(p.clone());
                out.push(Placed { piece: Piece::Word("the".into()), position: p.position });
                out.push(Placed { piece: Piece::Word("liquid".into()), position: p.position });
                if is_object(next) {
                    out.push(Placed { piece: Piece::Word("from".into()), position: p.position });
                }
                i += 1;
                continue;
            }
            _ => {}
        }
        // "the red cup's contents": the clause has its liquid already.
        if is_word(Some(p), "the") && is_word(next, "liquid") && clause(&out).iter().any(|q| is_word(Some(q), "liquid")) {
            i += 2;
            continue;
        }
        match &p.piece {
            // "the liquid in X into Y", "the contents of X" → "the liquid from X".
            Piece::Word(w) if (w == "into" || w == "of") && is_word(out.last(), "liquid") && is_object(next) => {
                out.push(Placed { piece: Piece::Word("from".into()), position: p.position });
            }
            // One "and" between clauses, none at either end, one "them".
            Piece::Word(w) if w == "and" && (out.is_empty() || is_word(out.last(), "and") || i + 1 == pieces.len()) => {}
            Piece::Word(w) if w == "them" && is_word(out.last(), "them") => {}
            _ => out.push(p.clone()),
        }
        i += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(pieces: &[Placed]) -> String {
        let parts: Vec<String> = pieces
            .iter()
            .map(|p| match &p.piece {
                Piece::Word(w) => w.clone(),
                Piece::Object { phrase, .. } => format!("[{phrase}]"),
            })
            .collect();
        parts.join(" ")
    }

    #[test]
    fn phrasings_become_the_templates_words() {
        for (typed, canonical) in [
            ("Put the red cube into the container.", "put [the red cube] into [the container]"),
            ("place a red block in the box", "put [a red block] into [the box]"),
            ("put the red cube on top of the blue brick", "stack [the red cube] on [the blue brick]"),
            ("pour the red cup into the blue cup", "pour the liquid from [the red cup] into [the blue cup]"),
            ("pour the water in the red cup into the box", "pour the liquid from [the red cup] into [the box]"),
            ("empty the red cup's contents into the bin", "pour the liquid from [the red cup] into [the bin]"),
            ("shut the box", "close [the lid]"),
            ("close the box's lid", "close [the box lid]"),
            ("take the lid off", "open [the lid]"),
            ("put the lid on the container", "close [the lid]"),
            (
                "stack the red cube onto the blue cube, then put them both in the bin",
                "stack [the red cube] on [the blue cube] and put them into [the bin]",
            ),
            ("put the red cube into the container, close it", "put [the red cube] into [the container] and close [the lid]"),
            ("please carefully open the lid now!", "open [the lid]"),
            ("Put every red object into the box.", "put every red object into [the box]"),
            ("place all the red things in the bin", "put every red object into [the bin]"),
            ("put the violet objects in the container", "put every purple object into [the container]"),
            ("put the objects that are not cylinders into the container", "put the objects that are not cylinders into [the container]"),
            ("move everything that isn't a cube into the box", "put the objects that are not cubes into [the box]"),
            ("put all objects except the cylinders in the bin", "put the objects that are not cylinders into [the bin]"),
            ("put the red object into the box", "put [the red object] into [the box]"),
        ] {
            assert_eq!(text(&normalise(typed)), canonical, "{typed}");
        }
    }

    #[test]
    fn unknown_words_stay_where_they_were_typed() {
        let p = normalise("put the red cube gingerly into the box");
        assert_eq!(p[2], Placed { piece: Piece::Word("gingerly".into()), position: 4 });
    }
}
