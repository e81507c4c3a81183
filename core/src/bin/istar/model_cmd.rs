//! `istar model ...`: the model's description.
use istar_core::data::features::ModelSize;
use istar_core::model::{weights, IstarModel, Method};
use istar_core::train::{Layout, TrainConfig};
use serde_json::json;

/// `istar model info`: parameter counts by component for every method and size, as `istar train`
/// builds them for the real-world suite; the methods with a projector also in the layouts before
/// ([`Layout`]): the shared trunk with the prompt space at the backbone's width ("width" is the
/// prompt space's), and two whole backbone instances (the VIMA-style table's).
pub fn info(json_out: bool) -> Result<(), String> {
    let device = burn::tensor::Device::flex();
    let mut rows = Vec::new();
    if !json_out {
        println!(
            "{:<11} {:<6} {:<13} {:>6} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>11}",
            "method", "size", "layout", "width", "prompt", "pre-action", "graph", "projector", "policy", "head", "total"
        );
    }
    for size in [ModelSize::Small, ModelSize::Large] {
        for method in Method::ALL {
            for cfg in TrainConfig::layout_configs(method, size, &Layout::ALL) {
                let layout = cfg.layout();
                let model = IstarModel::init(&cfg, &device).map_err(|e| e.to_string())?;
                let c = model.param_counts();
                if !json_out {
                    println!(
                        "{:<11} {:<6} {:<13} {:>6} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>11}",
                        method.name(),
                        size.name(),
                        layout,
                        cfg.prompt_width(),
                        c.prompt_encoder,
                        c.pre_action,
                        c.graph,
                        c.projector,
                        c.action_backbone,
                        c.head,
                        c.total
                    );
                }
                rows.push(json!({
                    "method": method.name(), "size": size.name(), "layout": layout, "prompt_width": cfg.prompt_width(),
                    "params": { "prompt_encoder": c.prompt_encoder, "pre_action": c.pre_action, "graph": c.graph,
                                "projector": c.projector, "action_backbone": c.action_backbone, "head": c.head, "total": c.total },
                    "config": cfg,
                }));
            }
        }
    }
    if json_out {
        println!("{}", json!({ "command": "model info", "models": rows }));
    }
    Ok(())
}

/// `istar model convert`: a weight file written again in another precision.
pub fn convert(from: &std::path::Path, to: &std::path::Path, precision: &str) -> Result<(), String> {
    let precision = weights::Precision::from_name(precision)?;
    if from == to {
        return Err(format!("--out is --weights ({}): write the converted file elsewhere", from.display()));
    }
    let before = std::fs::metadata(from).map_err(|e| format!("reading {}: {e}", from.display()))?.len();
    let model = weights::load(from, &burn::tensor::Device::flex(), None).map_err(|e| format!("{}: {e}", from.display()))?;
    weights::save_as(&model, to, precision).map_err(|e| e.to_string())?;
    let after = std::fs::metadata(to).map_err(|e| format!("reading {}: {e}", to.display()))?.len();
    println!(
        "{} ({} bytes) -> {} ({} bytes, {}, {:.0}%)",
        from.display(),
        before,
        to.display(),
        after,
        precision.name(),
        100.0 * after as f64 / before.max(1) as f64
    );
    Ok(())
}
