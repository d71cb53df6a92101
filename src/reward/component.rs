//! One reward component: what it measures on a molecule (its kind and that kind's keys), its weight
//! in the objective and its transform. A component's **raw** value is the measurement; its
//! **value** is the transform of the raw value (the raw value itself without a transform), and is what
//! the objective combines.

use serde::{Deserialize, Serialize};

use std::sync::Arc;

use crate::chem::{tanimoto, Descriptor, Fingerprint, Molecule, SaScorer, SmartsPattern};

use super::command::CommandSettings;
use super::http::{HttpSettings, DEFAULT_CONCURRENCY, DEFAULT_MAX_BATCH};
use super::transform::Transform;

/// What a component measures. The descriptors are RDKit's (see [`Descriptor`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ComponentKind {
    /// The sEH proxy's prediction on the task's scale: its output y / 8 (seh-proxy.md).
    Seh,
    /// Molecular weight (g/mol).
    Mw,
    /// Crippen logP.
    Logp,
    /// Topological polar surface area (Å²).
    Tpsa,
    /// QED, the quantitative estimate of drug-likeness (RDKit's `QED.qed`, mean weights), in (0, 1].
    Qed,
    /// Ertl and Schuffenhauer's synthetic-accessibility score, from 1 (easy) to 10 (hard); the
    /// recursion gflownet maps it to [0, 1] as (10 − x) / 9: `transform = { kind = "linear",
    /// low = 10, high = 1 }`.
    Sa,
    /// Hydrogen-bond donors.
    Hbd,
    /// Hydrogen-bond acceptors.
    Hba,
    RotatableBonds,
    Rings,
    /// The largest Tanimoto similarity to the `smiles` given, on the `fingerprint` chosen.
    Similarity,
    /// 1 when every `require` SMARTS matches and no `forbid` SMARTS does, else 0.
    Substructure,
    /// A scorer in another process, speaking JSON lines on its stdin and stdout (`command`: the
    /// program and its arguments; see [`super::command`]).
    Command,
    /// A scorer behind an HTTP endpoint (`url`; see [`super::http`]).
    Http,
}

/// The fingerprint a `similarity` component compares on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FingerprintKind {
    /// Morgan, radius 2, 2048 bits (`GetMorganFingerprintAsBitVect(mol, 2, nBits=2048)`).
    #[default]
    Morgan,
    /// RDKit's topological fingerprint with its defaults (`RDKFingerprint`).
    Rdkit,
}

/// A component as configured (`[[component]]` of an objective file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ComponentConfig {
    /// The user's name for it, unique in the objective; it names the component in every output
    /// (and CSV columns): 1 to 64 letters, digits, `_`, `-` or `.`, not starting with `.` or `-`.
    #[schema(pattern = "^[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}$")]
    pub name: String,
    pub kind: ComponentKind,
    /// Its weight in the combination (default 1).
    #[serde(default = "unit_weight")]
    #[schema(exclusive_minimum = 0.0, default = 1.0)]
    pub weight: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transform: Option<Transform>,
    /// `similarity`: the molecules to be similar to.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schema(max_items = 100)]
    pub smiles: Vec<String>,
    /// `similarity`: the fingerprint (default `morgan`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fingerprint: Option<FingerprintKind>,
    /// `substructure`: SMARTS that must all match.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schema(max_items = 100)]
    pub require: Vec<String>,
    /// `substructure`: SMARTS of which none may match.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schema(max_items = 100)]
    pub forbid: Vec<String>,
    /// `command`: the scorer's program and its arguments, run without a shell (a relative path is
    /// resolved from the trainer's working directory).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schema(max_items = 100)]
    pub command: Vec<String>,
    /// `http`: the endpoint to POST each request to (http or https).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(max_length = 2000)]
    pub url: Option<String>,
    /// `command`, `http`: seconds one request may take (for `command`, before the scorer is
    /// restarted; default 60).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(exclusive_minimum = 0.0, maximum = 86400.0)]
    pub timeout_s: Option<f64>,
    /// `command`, `http`: failed attempts in a row (a crash, a timeout, HTTP 5xx, a reply that is
    /// not the protocol's) after which scoring fails, and with it the run (default 3).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::whole::optional"
    )]
    #[schema(minimum = 1, maximum = 100)]
    pub max_failures: Option<u32>,
    /// `http`: requests in flight at once (default 4).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::whole::optional"
    )]
    #[schema(minimum = 1, maximum = 256)]
    pub concurrency: Option<usize>,
    /// `http`: most SMILES in one request (default 64).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::whole::optional"
    )]
    #[schema(minimum = 1, maximum = 10000)]
    pub max_batch: Option<usize>,
    /// `http`: the environment variable that holds the endpoint's bearer token (the token itself
    /// is never part of a config).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(pattern = "^FRAGFLOW_SCORER_[A-Z0-9_]{1,112}$")]
    pub token_env: Option<String>,
    /// `command`, `http`: the scorer's version, part of its identity in the score cache (with its
    /// kind and its `command` or `url`): change it when the scorer's scores change, and no score
    /// of the old one is reused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(max_length = 200)]
    pub version: Option<String>,
}

/// Most SMILES or SMARTS in one of a component's lists, and most characters in one of them.
pub const MAX_LIST: usize = 100;
pub const MAX_PATTERN_CHARS: usize = 1000;
/// Most characters in one argument of a `command`.
pub const MAX_ARGUMENT_CHARS: usize = 4096;
/// Seconds one request of an external scorer may take, and its failed attempts in a row that end
/// scoring, by default.
pub const DEFAULT_TIMEOUT_S: f64 = 60.0;
pub const DEFAULT_MAX_FAILURES: u32 = 3;
/// What an `http` component's `token_env` starts with.
pub const TOKEN_ENV_PREFIX: &str = "FRAGFLOW_SCORER_";

/// Checks a component's name: 1 to 64 letters, digits, `_`, `-` or `.`, the first not `.` or `-`.
pub fn check_name(name: &str) -> Result<(), String> {
    let ok = (1..=64).contains(&name.len())
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
        && !name.starts_with(['.', '-']);
    ok.then_some(()).ok_or_else(|| {
        "its name must be 1 to 64 letters, digits, '_', '-' or '.', not starting with '.' or '-'"
            .to_owned()
    })
}

fn unit_weight() -> f64 {
    1.0
}

/// A component ready to measure molecules: its config, checked, with what it needs made once.
#[derive(Debug, Clone)]
pub struct Component {
    pub config: ComponentConfig,
    /// `similarity`: the fingerprints of its molecules.
    targets: Vec<Fingerprint>,
    /// `sa`: the fragment-score table.
    sa: Option<Arc<SaScorer>>,
    /// `command`: how its scorer runs.
    command: Option<CommandSettings>,
    /// `http`: how its endpoint is reached.
    http: Option<HttpSettings>,
}

impl Component {
    /// Checks `config`: its weight, transform, and the keys its kind takes (and only those); the
    /// SMILES and SMARTS it names must parse. The error names the key.
    pub fn new(config: ComponentConfig) -> Result<Self, String> {
        if !(config.weight.is_finite() && config.weight > 0.0) {
            return Err(format!(
                "`weight` must be a finite number above 0, got {}",
                config.weight
            ));
        }
        for (key, list, longest) in [
            ("smiles", &config.smiles, MAX_PATTERN_CHARS),
            ("require", &config.require, MAX_PATTERN_CHARS),
            ("forbid", &config.forbid, MAX_PATTERN_CHARS),
            ("command", &config.command, MAX_ARGUMENT_CHARS),
        ] {
            if list.len() > MAX_LIST {
                return Err(format!(
                    "`{key}` holds {} entries: at most {MAX_LIST} are taken",
                    list.len()
                ));
            }
            if let Some(k) = list.iter().position(|s| s.len() > longest) {
                return Err(format!(
                    "`{key}[{k}]` has {} characters: at most {longest} are taken",
                    list[k].len()
                ));
            }
        }
        if let Some(version) = config.version.as_ref().filter(|v| v.len() > 200) {
            return Err(format!(
                "`version` has {} characters: at most 200 are taken",
                version.len()
            ));
        }
        if let Some(transform) = &config.transform {
            transform.check().map_err(|e| format!("`transform`: {e}"))?;
        }
        let kind = config.kind;
        let given = [
            ("smiles", !config.smiles.is_empty()),
            ("fingerprint", config.fingerprint.is_some()),
            ("require", !config.require.is_empty()),
            ("forbid", !config.forbid.is_empty()),
            ("command", !config.command.is_empty()),
            ("url", config.url.is_some()),
            ("timeout_s", config.timeout_s.is_some()),
            ("max_failures", config.max_failures.is_some()),
            ("concurrency", config.concurrency.is_some()),
            ("max_batch", config.max_batch.is_some()),
            ("token_env", config.token_env.is_some()),
            ("version", config.version.is_some()),
        ];
        let takes: &[&str] = match kind {
            ComponentKind::Similarity => &["smiles", "fingerprint"],
            ComponentKind::Substructure => &["require", "forbid"],
            ComponentKind::Command => &["command", "timeout_s", "max_failures", "version"],
            ComponentKind::Http => &[
                "url",
                "version",
                "timeout_s",
                "max_failures",
                "concurrency",
                "max_batch",
                "token_env",
            ],
            _ => &[],
        };
        if let Some((key, _)) = given
            .iter()
            .find(|(key, given)| *given && !takes.contains(key))
        {
            return Err(format!(
                "`{key}` is not a key of kind `{}`{}",
                kind_name(kind),
                if takes.is_empty() {
                    " (it takes only name, kind, weight and transform)".to_owned()
                } else {
                    format!(" (its own keys: {})", takes.join(", "))
                }
            ));
        }
        let mut targets = Vec::new();
        let mut sa = None;
        let mut command = None;
        let mut http = None;
        match kind {
            ComponentKind::Command => command = Some(command_settings(&config)?),
            ComponentKind::Http => http = Some(http_settings(&config)?),
            ComponentKind::Sa => {
                sa = Some(SaScorer::shared(&SaScorer::default_path()).map_err(|e| e.to_string())?);
            }
            ComponentKind::Similarity => {
                if config.smiles.is_empty() {
                    return Err("kind `similarity` needs `smiles`, a list of molecules".into());
                }
                let fingerprint = config.fingerprint.unwrap_or_default();
                for (k, smiles) in config.smiles.iter().enumerate() {
                    let mol =
                        Molecule::from_smiles(smiles).map_err(|e| format!("`smiles[{k}]`: {e}"))?;
                    targets.push(fingerprint_of(&mol, fingerprint));
                }
            }
            ComponentKind::Substructure => {
                if config.require.is_empty() && config.forbid.is_empty() {
                    return Err(
                        "kind `substructure` needs `require`, `forbid` or both: lists of SMARTS"
                            .into(),
                    );
                }
                for (key, list) in [("require", &config.require), ("forbid", &config.forbid)] {
                    for (k, smarts) in list.iter().enumerate() {
                        SmartsPattern::parse(smarts).map_err(|e| format!("`{key}[{k}]`: {e}"))?;
                    }
                }
            }
            _ => {}
        }
        Ok(Component {
            config,
            targets,
            sa,
            command,
            http,
        })
    }

    /// Whether the sEH proxy measures it (in a batch, after preparation), rather than RDKit on the
    /// molecule's own thread.
    pub fn is_seh(&self) -> bool {
        self.config.kind == ComponentKind::Seh
    }

    /// How its scorer runs, for a `command` component (scored in a batch, after preparation).
    pub fn command(&self) -> Option<&CommandSettings> {
        self.command.as_ref()
    }

    /// The scorer's identity in the score cache, for an external component: the SHA-256 (hex) of
    /// its kind, `command` or `url`, and `version`, i.e. what decides its scores. Its name, weight,
    /// transform, timeouts and concurrency do not: two components that differ only there share
    /// their scores.
    pub fn scorer_identity(&self) -> Option<String> {
        use sha2::{Digest, Sha256};
        if self.command.is_none() && self.http.is_none() {
            return None;
        }
        let c = &self.config;
        let what = serde_json::json!({
            "kind": c.kind,
            "command": c.command,
            "url": c.url,
            "version": c.version,
        });
        Some(format!("{:x}", Sha256::digest(what.to_string().as_bytes())))
    }

    /// How its endpoint is reached, for an `http` component (scored in a batch, after
    /// preparation).
    pub fn http(&self) -> Option<&HttpSettings> {
        self.http.as_ref()
    }

    /// The raw value of every component but `seh` and `command` (NaN there: the proxy and the
    /// scorer fill them in later, on the batch).
    pub fn measure(&self, mol: &Molecule) -> f64 {
        match self.config.kind {
            ComponentKind::Seh | ComponentKind::Command | ComponentKind::Http => f64::NAN,
            ComponentKind::Mw => mol.descriptor(Descriptor::MolWt),
            ComponentKind::Logp => mol.descriptor(Descriptor::LogP),
            ComponentKind::Qed => mol.qed(),
            ComponentKind::Sa => self
                .sa
                .as_ref()
                .map_or(f64::NAN, |scorer| scorer.score(mol)),
            ComponentKind::Tpsa => mol.descriptor(Descriptor::Tpsa),
            ComponentKind::Hbd => mol.descriptor(Descriptor::Hbd),
            ComponentKind::Hba => mol.descriptor(Descriptor::Hba),
            ComponentKind::RotatableBonds => mol.descriptor(Descriptor::RotatableBonds),
            ComponentKind::Rings => mol.descriptor(Descriptor::Rings),
            ComponentKind::Similarity => {
                let fp = fingerprint_of(mol, self.config.fingerprint.unwrap_or_default());
                self.targets
                    .iter()
                    .map(|t| tanimoto(&fp, t))
                    .fold(0.0, f64::max)
            }
            ComponentKind::Substructure => {
                // Checked to parse in `new`; parsed again here because a pattern cannot cross
                // threads (an RDKit query molecule).
                let matches = |smarts: &String| {
                    SmartsPattern::parse(smarts).is_ok_and(|pattern| pattern.matches(mol))
                };
                let ok = self.config.require.iter().all(matches)
                    && !self.config.forbid.iter().any(matches);
                if ok {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }

    /// The component's value: its transform of `raw`, or `raw` without one.
    pub fn value(&self, raw: f64) -> f64 {
        self.config.transform.map_or(raw, |t| t.apply(raw))
    }
}

/// The keys `command` and `http` share, checked: the timeout and the failures in a row.
fn attempts(config: &ComponentConfig) -> Result<(std::time::Duration, u32), String> {
    let timeout_s = config.timeout_s.unwrap_or(DEFAULT_TIMEOUT_S);
    if !(timeout_s.is_finite() && timeout_s > 0.0 && timeout_s <= 86_400.0) {
        return Err(format!(
            "`timeout_s` must be a number of seconds above 0 and at most 86400, got {timeout_s}"
        ));
    }
    let max_failures = config.max_failures.unwrap_or(DEFAULT_MAX_FAILURES);
    if !(1..=100).contains(&max_failures) {
        return Err(format!(
            "`max_failures` must be 1 to 100, got {max_failures}"
        ));
    }
    Ok((std::time::Duration::from_secs_f64(timeout_s), max_failures))
}

/// An `http` component's settings, its keys checked.
fn http_settings(config: &ComponentConfig) -> Result<HttpSettings, String> {
    let Some(text) = &config.url else {
        return Err("kind `http` needs `url`, the endpoint to POST each batch to".into());
    };
    if text.len() > 2000 {
        return Err(format!(
            "`url` has {} characters: at most 2000 are taken",
            text.len()
        ));
    }
    let url = url::Url::parse(text).map_err(|e| format!("`url`: {e}"))?;
    if !matches!(url.scheme(), "http" | "https") || url.host().is_none() {
        return Err(format!(
            "`url` must be an http or https URL with a host, got {text:?}"
        ));
    }
    let (timeout, max_failures) = attempts(config)?;
    let concurrency = config.concurrency.unwrap_or(DEFAULT_CONCURRENCY);
    if !(1..=256).contains(&concurrency) {
        return Err(format!("`concurrency` must be 1 to 256, got {concurrency}"));
    }
    let max_batch = config.max_batch.unwrap_or(DEFAULT_MAX_BATCH);
    if !(1..=10_000).contains(&max_batch) {
        return Err(format!("`max_batch` must be 1 to 10000, got {max_batch}"));
    }
    if let Some(variable) = &config.token_env {
        // Only variables meant for scorers: an objective must not send the process's other
        // secrets (its database URL, the service's own token) to a host it names.
        let ok = variable.len() <= 128
            && variable
                .strip_prefix(TOKEN_ENV_PREFIX)
                .is_some_and(|rest| !rest.is_empty())
            && variable
                .chars()
                .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_');
        if !ok {
            return Err(format!(
                "`token_env` must name an environment variable {TOKEN_ENV_PREFIX}<NAME> \
                 (capitals, digits and '_'), got {variable:?}"
            ));
        }
    }
    Ok(HttpSettings {
        url: text.clone(),
        timeout,
        max_failures,
        concurrency,
        max_batch,
        token_env: config.token_env.clone(),
    })
}

/// A `command` component's settings, its keys checked.
fn command_settings(config: &ComponentConfig) -> Result<CommandSettings, String> {
    if config.command.is_empty() {
        return Err(
            "kind `command` needs `command`, the scorer's program and its arguments, e.g. \
             [\"python3\", \"examples/qed_scorer.py\"]"
                .into(),
        );
    }
    let (timeout, max_failures) = attempts(config)?;
    Ok(CommandSettings {
        argv: config.command.clone(),
        timeout,
        max_failures,
    })
}

fn fingerprint_of(mol: &Molecule, kind: FingerprintKind) -> Fingerprint {
    match kind {
        FingerprintKind::Morgan => mol.morgan_fingerprint(2, 2048),
        FingerprintKind::Rdkit => mol.rdkit_fingerprint(),
    }
}

/// A kind's name as written in a config.
pub fn kind_name(kind: ComponentKind) -> String {
    serde_json::to_value(kind)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(text: &str) -> ComponentConfig {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn keys_belong_to_their_kind() {
        let err =
            Component::new(config("name = \"w\"\nkind = \"mw\"\nsmiles = [\"CCO\"]")).unwrap_err();
        assert!(err.contains("`smiles`") && err.contains("`mw`"), "{err}");
        let err = Component::new(config("name = \"s\"\nkind = \"similarity\"")).unwrap_err();
        assert!(err.contains("needs `smiles`"), "{err}");
        let err = Component::new(config(
            "name = \"s\"\nkind = \"similarity\"\nsmiles = [\"CCO\", \"C1CC\"]",
        ))
        .unwrap_err();
        assert!(err.contains("`smiles[1]`"), "{err}");
        let err = Component::new(config(
            "name = \"s\"\nkind = \"substructure\"\nforbid = [\"C(=O\"]",
        ))
        .unwrap_err();
        assert!(err.contains("`forbid[0]`"), "{err}");
        let err = Component::new(config("name = \"m\"\nkind = \"mw\"\nweight = 0")).unwrap_err();
        assert!(err.contains("`weight`"), "{err}");
        let unknown = toml::from_str::<ComponentConfig>("name = \"q\"\nkind = \"qedx\"");
        assert!(unknown.unwrap_err().to_string().contains("qedx"));
        let extra = toml::from_str::<ComponentConfig>("name = \"m\"\nkind = \"mw\"\nwieght = 2");
        assert!(extra.unwrap_err().to_string().contains("wieght"));
    }

    #[test]
    fn integer_keys_take_whole_numbers_however_written() {
        let json = r#"{"name": "e", "kind": "http", "url": "http://127.0.0.1:1/", "concurrency": 8.0,
            "max_batch": 16, "max_failures": 2.0}"#;
        let http = Component::new(serde_json::from_str(json).unwrap()).unwrap();
        let settings = http.http().unwrap();
        assert_eq!(
            (
                settings.concurrency,
                settings.max_batch,
                settings.max_failures
            ),
            (8, 16, 2)
        );
        let half = r#"{"name": "e", "kind": "http", "url": "http://h/", "concurrency": 8.5}"#;
        assert!(serde_json::from_str::<ComponentConfig>(half).is_err());
        let toml = config("name = \"c\"\nkind = \"command\"\ncommand = [\"x\"]\nmax_failures = 4");
        assert_eq!(
            Component::new(toml)
                .unwrap()
                .command()
                .unwrap()
                .max_failures,
            4
        );
        let err = Component::new(config("name = \"c\"\nkind = \"command\"")).unwrap_err();
        assert!(err.contains("needs `command`"), "{err}");
        let err = Component::new(config("name = \"h\"\nkind = \"http\"\nurl = \"ftp://h/\""))
            .unwrap_err();
        assert!(err.contains("http or https"), "{err}");
        let err = Component::new(config(
            "name = \"h\"\nkind = \"http\"\nurl = \"http://h/\"\ntoken_env = \"HOME\"",
        ))
        .unwrap_err();
        assert!(err.contains("FRAGFLOW_SCORER_"), "{err}");
        let err = Component::new(config("name = \"m\"\nkind = \"mw\"\ntimeout_s = 3")).unwrap_err();
        assert!(
            err.contains("`timeout_s` is not a key of kind `mw`"),
            "{err}"
        );
    }

    #[test]
    fn measures_and_values() {
        let aspirin = Molecule::from_smiles("CC(=O)Oc1ccccc1C(=O)O").unwrap();
        let mw = Component::new(config(
            "name = \"mw\"\nkind = \"mw\"\ntransform = { kind = \"step\", high = 500 }",
        ))
        .unwrap();
        let raw = mw.measure(&aspirin);
        assert!((raw - 180.159).abs() < 1e-3);
        assert_eq!(mw.value(raw), 1.0);
        let same = Component::new(config(
            "name = \"s\"\nkind = \"similarity\"\nsmiles = [\"CCO\", \"CC(=O)Oc1ccccc1C(=O)O\"]",
        ))
        .unwrap();
        assert_eq!(same.measure(&aspirin), 1.0);
        let acid = Component::new(config(
            "name = \"a\"\nkind = \"substructure\"\nrequire = [\"C(=O)[OH]\"]\nforbid = [\"[#7]\"]",
        ))
        .unwrap();
        assert_eq!(acid.measure(&aspirin), 1.0);
        let pyridine = Molecule::from_smiles("OC(=O)c1ccncc1").unwrap();
        assert_eq!(acid.measure(&pyridine), 0.0);
    }
}
