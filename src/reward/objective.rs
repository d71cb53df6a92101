//! The objective: what a molecule is worth. The one contract every run, job and score goes through:
//! components measured on the molecule, each transformed, then combined into the flat reward
//!
//!   geometric: r = clip(Π_i max(v_i, 0)^(w_i / W), 1e-4, 100)
//!   sum:       r = clip(Σ_i w_i v_i / W, 1e-4, 100),                W = Σ_i w_i,
//!
//! (REINVENT 4's two aggregations), from which the objectives learn ℓ = β ln r (`chain`). The
//! default objective is the sEH task's: one component `seh` (the proxy's y / 8), so that
//! r = clip(y / 8, 1e-4, 100) as fragment-mdp.md §9 defines it.

use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::chem::Molecule;
use crate::names;

use super::cache::{ScoreCache, ScoreStore};
use super::chain::{MAX_FLAT_REWARD, MIN_FLAT_REWARD};
use super::command::CommandScorer;
use super::component::{check_name, Component, ComponentConfig, ComponentKind};
use super::external::{External, ExternalScorer, ExternalSlot};
use super::http::HttpScorer;
use super::{ProxyGraph, SehProxy};

/// How the components' values are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Combine {
    /// The weighted geometric mean Π_i max(v_i, 0)^(w_i / W): a component at 0 makes the molecule
    /// worth nothing (all criteria must hold).
    #[default]
    Geometric,
    /// The weighted arithmetic mean Σ_i w_i v_i / W: criteria trade off.
    Sum,
}

/// An objective as configured: an objective file, or `[objective]` of a train or study config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ObjectiveConfig {
    #[serde(default)]
    pub combine: Combine,
    /// The components, 1 to [`MAX_COMPONENTS`], names unique.
    #[serde(rename = "component")]
    #[schema(min_items = 1, max_items = 32)]
    pub components: Vec<ComponentConfig>,
}

/// Most components of one objective (each is computed for every molecule).
pub const MAX_COMPONENTS: usize = 32;

impl ObjectiveConfig {
    /// The sEH task's objective: the proxy alone.
    pub fn seh() -> Self {
        ObjectiveConfig {
            combine: Combine::Geometric,
            components: vec![ComponentConfig {
                name: "seh".into(),
                kind: ComponentKind::Seh,
                weight: 1.0,
                transform: None,
                smiles: Vec::new(),
                fingerprint: None,
                require: Vec::new(),
                forbid: Vec::new(),
                command: Vec::new(),
                url: None,
                timeout_s: None,
                max_failures: None,
                concurrency: None,
                max_batch: None,
                token_env: None,
                version: None,
            }],
        }
    }

    /// Whether it is the sEH task's (whose outputs carry no component values).
    pub fn is_seh(&self) -> bool {
        *self == ObjectiveConfig::seh()
    }

    /// The CSV columns of a molecule's component values, two per component in order: the header
    /// `<name>_raw` or `<name>_value`, the component's name, and which of its values it holds
    /// (`raw` or `value`, the keys of its JSON `components`). Every CSV export writes these.
    pub fn value_columns(&self) -> Vec<(String, String, &'static str)> {
        self.components
            .iter()
            .flat_map(|c| {
                ["raw", "value"].map(|part| (format!("{}_{part}", c.name), c.name.clone(), part))
            })
            .collect()
    }

    /// Reads an objective from TOML text; unknown keys are refused, and the error names the key.
    pub fn from_toml(text: &str) -> Result<Self, ObjectiveError> {
        toml::from_str(text).map_err(|e| ObjectiveError::Syntax(e.message().to_owned()))
    }

    /// Checks every component (names unique and valid, each kind's keys, transforms, SMILES and
    /// SMARTS) without loading the proxy.
    pub fn check(&self) -> Result<(), ObjectiveError> {
        self.components().map(|_| ())
    }

    /// The components, each checked.
    fn components(&self) -> Result<Vec<Component>, ObjectiveError> {
        if self.components.is_empty() {
            return Err(ObjectiveError::Empty);
        }
        if self.components.len() > MAX_COMPONENTS {
            return Err(ObjectiveError::TooMany(self.components.len()));
        }
        let mut components = Vec::with_capacity(self.components.len());
        for (index, c) in self.components.iter().enumerate() {
            let fail = |reason: String| ObjectiveError::Component {
                index,
                name: names::shown(&c.name),
                reason,
            };
            check_name(&c.name).map_err(fail)?;
            if let Some(first) = self.components[..index]
                .iter()
                .position(|d| d.name == c.name)
            {
                return Err(ObjectiveError::DuplicateName {
                    first,
                    second: index,
                    name: c.name.clone(),
                });
            }
            components.push(Component::new(c.clone()).map_err(fail)?);
        }
        Ok(components)
    }

    /// A short name: `seh` for the sEH task's, else the combination and its components,
    /// e.g. `geometric(seh, qed, sa×2)` (weights other than 1 shown).
    pub fn label(&self) -> String {
        if self.is_seh() {
            return "seh".into();
        }
        let combine = match self.combine {
            Combine::Geometric => "geometric",
            Combine::Sum => "sum",
        };
        let parts: Vec<String> = self
            .components
            .iter()
            .map(|c| {
                if c.weight == 1.0 {
                    c.name.clone()
                } else {
                    format!("{}×{}", c.name, c.weight)
                }
            })
            .collect();
        format!("{combine}({})", parts.join(", "))
    }

    /// Whether it needs the sEH proxy.
    pub fn uses_seh(&self) -> bool {
        self.components.iter().any(|c| c.kind == ComponentKind::Seh)
    }

    /// Whether it has an external scorer (a `command` component runs a program, an `http` one
    /// reaches a host of its choosing): a service takes such an objective only when its operator
    /// allows it.
    pub fn uses_external(&self) -> bool {
        self.components
            .iter()
            .any(|c| matches!(c.kind, ComponentKind::Command | ComponentKind::Http))
    }
}

/// Why an objective could not be made.
#[derive(Debug, Error)]
pub enum ObjectiveError {
    #[error("the objective does not read: {0}")]
    Syntax(String),
    #[error("the objective has no component: give at least one [[component]]")]
    Empty,
    #[error("the objective has {0} components: at most {MAX_COMPONENTS} are taken")]
    TooMany(usize),
    #[error("component {index} ({name}): {reason}")]
    Component {
        index: usize,
        name: String,
        reason: String,
    },
    #[error("components {first} and {second} are both named `{name}`: names must be unique")]
    DuplicateName {
        first: usize,
        second: usize,
        name: String,
    },
    #[error("a component is `seh`, but no sEH proxy was given to score it with")]
    NoProxy,
}

/// An objective ready to score: its components checked, the proxy loaded if a component needs it.
pub struct Objective {
    config: ObjectiveConfig,
    preparer: Arc<Preparer>,
    proxy: Option<SehProxy>,
    /// The external components' scorers, each at its place in a molecule's raw values, and the
    /// cache of their verdicts; shared with a thread that scores one batch while the next is
    /// prepared.
    external: Arc<External>,
    /// Whether a user gave it: only then do outputs carry the components' values (the sEH task's
    /// outputs stay as they were).
    explicit: bool,
}

/// A component's two values for one molecule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ComponentValue {
    pub raw: f64,
    pub value: f64,
}

/// Every component's values for one molecule, by name in the objective's order; in JSON
/// `{"<name>": {"raw": x, "value": y}, ...}`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ComponentValues(pub Vec<(String, ComponentValue)>);

impl Serialize for ComponentValues {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_map(self.0.iter().map(|(name, v)| (name, v)))
    }
}

impl<'de> Deserialize<'de> for ComponentValues {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let map = serde_json::Map::deserialize(deserializer)?;
        map.into_iter()
            .map(|(name, v)| {
                serde_json::from_value(v)
                    .map(|v| (name, v))
                    .map_err(serde::de::Error::custom)
            })
            .collect::<Result<_, _>>()
            .map(ComponentValues)
    }
}

impl ComponentValues {
    /// The values of the component named `name`.
    pub fn get(&self, name: &str) -> Option<ComponentValue> {
        self.0.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
    }
}

impl Objective {
    /// The objective `config` describes: the sEH task's ([`Objective::seh`], outputs as they always
    /// were) when it is that one, else a user's ([`Objective::new`]).
    pub fn from_config(config: &ObjectiveConfig, proxy: SehProxy) -> Result<Self, ObjectiveError> {
        if config.is_seh() {
            Ok(Objective::seh(proxy))
        } else {
            Objective::new(config.clone(), Some(proxy))
        }
    }

    /// The sEH task's objective over `proxy`.
    pub fn seh(proxy: SehProxy) -> Self {
        let config = ObjectiveConfig::seh();
        let components = config.components().expect("the sEH objective is valid");
        Objective {
            config,
            preparer: Arc::new(Preparer {
                components,
                proxy_graph: true,
            }),
            proxy: Some(proxy),
            external: Arc::default(),
            explicit: false,
        }
    }

    /// Checks a user's objective. `proxy` is needed when a component is `seh`
    /// ([`ObjectiveConfig::uses_seh`]), and dropped otherwise.
    pub fn new(config: ObjectiveConfig, proxy: Option<SehProxy>) -> Result<Self, ObjectiveError> {
        let components = config.components()?;
        let proxy = if config.uses_seh() {
            Some(proxy.ok_or(ObjectiveError::NoProxy)?)
        } else {
            None
        };
        let slots = components
            .iter()
            .enumerate()
            .filter_map(|(k, c)| {
                let name = &c.config.name;
                let scorer = match (c.command(), c.http()) {
                    (Some(settings), _) => ExternalScorer::Command(Mutex::new(CommandScorer::new(
                        name,
                        settings.clone(),
                    ))),
                    (None, Some(settings)) => {
                        ExternalScorer::Http(HttpScorer::new(name, settings.clone()))
                    }
                    (None, None) => return None,
                };
                Some(ExternalSlot {
                    slot: k,
                    identity: c.scorer_identity().expect("an external component"),
                    scorer,
                })
            })
            .collect();
        Ok(Objective {
            config,
            preparer: Arc::new(Preparer {
                components,
                proxy_graph: proxy.is_some(),
            }),
            proxy,
            external: Arc::new(External {
                slots,
                cache: ScoreCache::default(),
            }),
            explicit: true,
        })
    }

    pub fn config(&self) -> &ObjectiveConfig {
        &self.config
    }

    /// Whether a user configured it (outputs then carry the components' values).
    pub fn is_explicit(&self) -> bool {
        self.explicit
    }

    /// The components' names, in the objective's order.
    pub fn component_names(&self) -> impl Iterator<Item = &str> {
        self.preparer
            .components
            .iter()
            .map(|c| c.config.name.as_str())
    }

    /// The sEH proxy, when a component uses it.
    pub fn proxy(&self) -> Option<&SehProxy> {
        self.proxy.as_ref()
    }

    /// The external components (scorers and the cache of their verdicts), to share with a
    /// thread that scores a batch's.
    pub fn external(&self) -> Arc<External> {
        Arc::clone(&self.external)
    }

    /// Whether a component is scored outside fragflow.
    pub fn has_external_scorers(&self) -> bool {
        !self.external.is_empty()
    }

    /// Shares the external scorers' verdicts through `store` (the service's database), so that a
    /// molecule is scored once per scorer across runs, jobs and workers.
    pub fn set_score_store(&self, store: Arc<dyn ScoreStore>) {
        self.external.cache.set_store(store);
    }

    /// What measures a molecule on its own thread (shared with the threads that prepare inputs).
    pub fn preparer(&self) -> Arc<Preparer> {
        Arc::clone(&self.preparer)
    }

    /// The components' values and the flat reward of one molecule, from its raw values (the proxy's
    /// y already in place of `seh`'s NaN, as y / 8). NaN combines as 0 (the reward's floor).
    pub fn combine(&self, raw: &[f64]) -> (Vec<ComponentValue>, f32) {
        let components = &self.preparer.components;
        let values: Vec<ComponentValue> = components
            .iter()
            .zip(raw)
            .map(|(c, &raw)| ComponentValue {
                raw,
                value: c.value(raw),
            })
            .collect();
        let reward = match values.as_slice() {
            // One component is its own mean: no power or logarithm to round it.
            [only] => only.value,
            _ => {
                let total: f64 = components.iter().map(|c| c.config.weight).sum();
                let weighted = components.iter().zip(&values);
                match self.config.combine {
                    Combine::Geometric => weighted
                        .map(|(c, v)| v.value.max(0.0).powf(c.config.weight / total))
                        .product(),
                    Combine::Sum => {
                        weighted
                            .map(|(c, v)| c.config.weight * v.value)
                            .sum::<f64>()
                            / total
                    }
                }
            }
        };
        let reward = if reward.is_nan() { 0.0 } else { reward };
        let reward = (reward as f32).clamp(MIN_FLAT_REWARD, MAX_FLAT_REWARD);
        (values, reward)
    }

    /// Where the proxy's value goes in a molecule's raw values: the `seh` components' places.
    pub fn seh_slots(&self) -> Vec<usize> {
        self.preparer
            .components
            .iter()
            .enumerate()
            .filter(|(_, c)| c.is_seh())
            .map(|(k, _)| k)
            .collect()
    }
}

/// The part of an objective that measures one molecule where its RDKit molecule lives: every
/// component but the proxy, which runs later on the batch.
#[derive(Debug)]
pub struct Preparer {
    components: Vec<Component>,
    /// Whether the proxy's graph is made (a component is `seh`).
    proxy_graph: bool,
}

impl Preparer {
    /// The molecule with its canonical SMILES (`smiles`), its proxy graph if the objective needs one,
    /// and every component's raw value but `seh`'s (NaN until the proxy runs).
    pub fn prepare(&self, mol: &Molecule, smiles: String) -> PreparedMolecule {
        let graph = self.proxy_graph.then(|| ProxyGraph::from_molecule(mol));
        let raw = self.components.iter().map(|c| c.measure(mol)).collect();
        PreparedMolecule { smiles, graph, raw }
    }
}

/// What the batch step needs of one molecule: its canonical SMILES, the proxy's graph when the
/// objective uses the proxy, and the raw values of the other components (measured on the molecule's
/// thread, where its RDKit molecule lives).
#[derive(Debug, Clone)]
pub struct PreparedMolecule {
    pub smiles: String,
    pub graph: Option<ProxyGraph>,
    pub raw: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn objective(text: &str) -> Result<Objective, ObjectiveError> {
        Objective::new(ObjectiveConfig::from_toml(text)?, None)
    }

    const TWO: &str = r#"
        combine = "geometric"
        [[component]]
        name = "mw"
        kind = "mw"
        weight = 1
        transform = { kind = "linear", low = 0, high = 400 }
        [[component]]
        name = "rings"
        kind = "rings"
        weight = 3
        transform = { kind = "linear", low = 0, high = 4 }
    "#;

    #[test]
    fn geometric_and_sum_follow_their_formulas() {
        let geometric = objective(TWO).unwrap();
        let (values, reward) = geometric.combine(&[100.0, 2.0]);
        assert_eq!(values[0].value, 0.25);
        assert_eq!(values[1].value, 0.5);
        let expected = 0.25f64.powf(0.25) * 0.5f64.powf(0.75);
        assert_eq!(reward, expected as f32);
        let sum = objective(&TWO.replace("geometric", "sum")).unwrap();
        assert_eq!(
            sum.combine(&[100.0, 2.0]).1,
            ((0.25 + 3.0 * 0.5) / 4.0) as f32
        );
        // A component at 0 (or below, or NaN) floors a geometric mean.
        assert_eq!(geometric.combine(&[0.0, 2.0]).1, MIN_FLAT_REWARD);
        assert_eq!(geometric.combine(&[f64::NAN, 2.0]).1, MIN_FLAT_REWARD);
        assert_eq!(sum.combine(&[1e9, 4.0]).1, 1.0);
    }

    #[test]
    fn the_default_objective_is_the_flat_reward_of_the_task() {
        let config = ObjectiveConfig::seh();
        let components: Vec<Component> = config
            .components
            .iter()
            .cloned()
            .map(|c| Component::new(c).unwrap())
            .collect();
        let objective = Objective {
            config,
            preparer: Arc::new(Preparer {
                components,
                proxy_graph: false,
            }),
            proxy: None,
            external: Arc::default(),
            explicit: false,
        };
        for y in [2.631_1f32, -0.4, 1e6, f32::NAN, 7.999] {
            let raw = f64::from(y) / 8.0;
            assert_eq!(
                objective.combine(&[raw]).1.to_bits(),
                super::super::flat_reward(y).to_bits(),
                "{y}"
            );
        }
    }

    #[test]
    fn errors_name_what_is_wrong() {
        let err = |text: &str| objective(text).err().unwrap().to_string();
        assert!(err("combine = \"sum\"\ncomponent = []").contains("no component"));
        assert!(
            err("combine = \"mean\"\n[[component]]\nname = \"m\"\nkind = \"mw\"").contains("mean")
        );
        assert!(err("colour = 1\n[[component]]\nname = \"m\"\nkind = \"mw\"").contains("colour"));
        let twice = err("[[component]]\nname = \"m\"\nkind = \"mw\"\n[[component]]\nname = \"m\"\nkind = \"logp\"");
        assert!(twice.contains("components 0 and 1"), "{twice}");
        let named = err("[[component]]\nname = \"a b\"\nkind = \"mw\"");
        assert!(named.contains("component 0"), "{named}");
        let proxy = err("[[component]]\nname = \"s\"\nkind = \"seh\"");
        assert!(proxy.contains("no sEH proxy"), "{proxy}");
    }
}
