//! `istar model ...`: the model's description.
use istar_core::data::features::{suite_config, ModelSize};
use istar_core::model::{IstarModel, Method};
use serde_json::json;

/// `istar model info`: parameter counts by component for every method and size.
pub fn info(json_out: bool) -> Result<(), String> {
    let device = burn::tensor::Device::flex();
    let mut rows = Vec::new();
    if !json_out {
        println!(
            "{:<11} {:<6} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>11}",
            "method", "size", "prompt", "pre-action", "graph", "projector", "policy", "head", "total"
        );
    }
    for size in [ModelSize::Small, ModelSize::Large] {
        for method in Method::ALL {
            let cfg = suite_config(method, size);
            let model = IstarModel::init(&cfg, &device).map_err(|e| e.to_string())?;
            let c = model.param_counts();
            let size_name = if size == ModelSize::Small { "small" } else { "large" };
            if !json_out {
                println!(
                    "{:<11} {:<6} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>11}",
                    method.name(), size_name, c.prompt_encoder, c.pre_action, c.graph, c.projector, c.action_backbone, c.head, c.total
                );
            }
            rows.push(json!({
                "method": method.name(), "size": size_name,
                "params": { "prompt_encoder": c.prompt_encoder, "pre_action": c.pre_action, "graph": c.graph,
                            "projector": c.projector, "action_backbone": c.action_backbone, "head": c.head, "total": c.total },
                "config": cfg,
            }));
        }
    }
    if json_out {
        println!("{}", json!({ "command": "model info", "models": rows }));
    }
    Ok(())
}
