//! Model specs: a comma list of effect names (temporary; model files land with diagnose).

use super::{Model, ModelConfig, ModelError};

pub fn parse_spec(spec: &str, cfg: &ModelConfig) -> Result<Model, ModelError> {
    let names: Vec<&str> = spec
        .split(',')
        .map(|s| s.trim())
        .filter(|s| !s.is_empty())
        .collect();
    Model::new(&names, cfg.clone())
}
