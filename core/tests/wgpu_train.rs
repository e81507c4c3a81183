//! The training step on burn-wgpu against the CPU backend (`cargo test -p istar-core --features
//! wgpu --test wgpu_train`; needs a GPU or a software Vulkan such as Mesa's llvmpipe). Not built
//! without the feature, so CI, which does not build burn-wgpu, never runs it.
#![cfg(feature = "wgpu")]
use burn::tensor::Device;
use istar_core::bench::{self, TrainStep};
use istar_core::data::features::ModelSize;
use istar_core::model::{weights, IstarModel, Method};
use istar_core::train::{Layout, TrainBackend, TrainConfig, Trainer};

/// The same weights, batch and recipe window on both backends: the losses of the first steps
/// agree within 1e-3 (relative, or absolute below 1), Adam's updates included.
#[test]
fn the_same_steps_give_the_same_losses_on_wgpu_and_on_flex() {
    let data = bench::place_dataset(2, 0).expect("demonstrations");
    for method in [Method::Goal, Method::Istar] {
        let cfg = TrainConfig::new(method, ModelSize::Tiny, 0).model_config();
        let init = IstarModel::init_seeded(&cfg, &Device::flex().autodiff(), 0).expect("a model");
        let bytes = weights::to_bytes(&init).expect("serialises");
        let mut losses = Vec::new();
        for backend in [TrainBackend::Flex, TrainBackend::Wgpu] {
            let mut step = TrainStep::from_weights(&bytes, method, ModelSize::Tiny, Layout::Shared, &data, 8, 4, backend).expect("a step");
            losses.push((0..4).map(|_| step.step().expect("a step runs")).collect::<Vec<f64>>());
        }
        for (i, (f, w)) in losses[0].iter().zip(&losses[1]).enumerate() {
            assert!(f.is_finite() && w.is_finite(), "{method:?} step {i}: {f} vs {w}");
            assert!((f - w).abs() <= 1e-3 * f.abs().max(1.0), "{method:?} step {i}: flex {f} vs wgpu {w}");
        }
    }
}

/// A run trained on wgpu resumes on Flex from its checkpoint, and the other way round: the
/// checkpoint holds no trace of the backend.
#[test]
fn a_wgpu_checkpoint_resumes_on_flex_and_back() {
    let data = bench::place_dataset(2, 0).expect("demonstrations");
    let dir = std::env::temp_dir().join(format!("istar-wgpu-resume-{}", std::process::id()));
    let mut cfg = TrainConfig::new(Method::Istar, ModelSize::Tiny, 0);
    cfg.steps = 6;
    cfg.lanes = 2;
    cfg.log_every = 1;
    cfg.checkpoint_every = 2;
    let run = |backend: TrainBackend, resume: bool, until: usize| {
        Trainer::new(cfg.clone(), &data, &dir).unwrap().with_backend(backend).run_until(resume, Some(until), &mut |_| {}).unwrap()
    };
    run(TrainBackend::Wgpu, false, 2);
    run(TrainBackend::Flex, true, 4);
    let s = run(TrainBackend::Wgpu, true, 6);
    assert_eq!(s.steps, 6);
    assert!(s.final_record.is_some_and(|r| r.total.is_finite()));
    let _ = std::fs::remove_dir_all(dir);
}
