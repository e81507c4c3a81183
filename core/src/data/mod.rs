//! From the simulator to the model: the closed word vocabulary of the task suite, prompt
//! tokens (words and object references), and object/proprio features.
pub mod demos;
pub mod features;
pub mod lexicon;
pub mod vocab;
