//! The parameters a sensitivity profiles: by default each effect's fault parameters in
//! catalog order, free ones only; named ones checked free in the fit.

use crate::error::Result;
use crate::model::{Model, CATALOG};
use crate::{bail, fail};

/// Fault parameters profiled by default: each effect's (`Effect::fault_params`), its
/// effects in catalog order (then any not in the catalog), each once, where the model has
/// them free.
pub fn fault_params(model: &Model) -> Vec<String> {
    let rank = |e: &&Box<dyn crate::model::Effect>| {
        CATALOG
            .iter()
            .position(|c| *c == e.name())
            .unwrap_or(CATALOG.len())
    };
    let mut effects: Vec<_> = model.effects.iter().collect();
    effects.sort_by_key(rank);
    let mut out: Vec<String> = Vec::new();
    for name in effects.iter().flat_map(|e| e.fault_params()) {
        let free = model
            .params
            .index(&name)
            .is_some_and(|i| !model.params.specs[i].fixed);
        if free && !out.contains(&name) {
            out.push(name);
        }
    }
    out
}

/// Model indices of the named parameters, each free in this fit (else the error names it).
pub(super) fn free_indices(model: &Model, params: &[String]) -> Result<Vec<usize>> {
    params
        .iter()
        .map(|name| {
            let i = model
                .params
                .index(name)
                .ok_or_else(|| fail!("sensitivity: the model has no parameter '{name}'"))?;
            if model.params.specs[i].fixed {
                bail!("sensitivity: '{name}' is held in this fit");
            }
            Ok(i)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use crate::model::{Model, ModelConfig};

    /// The default profiles are the effects' fault parameters in catalog order, free ones
    /// only: the spec's order does not change them.
    #[test]
    fn fault_params_come_from_the_effects() {
        let names =
            |e: &[&str]| super::fault_params(&Model::new(e, ModelConfig::default()).unwrap());
        let breakage = [
            "rotation",
            "mesh",
            "breakage_pulse",
            "breakage_shift",
            "mesh_fm",
            "mesh_am",
        ];
        assert_eq!(
            names(&breakage),
            ["am1", "beta1", "k_m", "k_km1", "theta_b", "kappa_b"]
        );
        // the whole catalog: every effect's, in catalog order
        assert_eq!(
            names(crate::model::CATALOG),
            ["am1", "beta1", "g_d", "k_m", "k_km1", "theta_b", "kappa_b", "drift", "a_rp"]
        );
        assert!(names(&["rotation", "mesh"]).is_empty());
    }
}
