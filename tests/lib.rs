//! Shared helpers of the integration tests.
use istar_core::sim::episode::{run_episode, Episode, EpisodeConfig, ExpertPolicy};
use istar_core::sim::tasks::TaskSpec;

/// Runs the scripted expert on one seeded episode.
pub fn expert_episode(spec: &TaskSpec) -> Episode {
    let mut policy = ExpertPolicy::new();
    match run_episode(spec, &mut policy, &EpisodeConfig::for_variant(spec.variant), &mut |_, _| {}) {
        Ok(ep) => ep,
        Err(e) => panic!("episode {:?} seed {} refused: {e}", spec.variant, spec.seed),
    }
}
