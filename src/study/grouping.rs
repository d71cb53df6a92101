//! Which runs are seeds of one method: the dashboard's grouping of a service's runs. Runs whose
//! configurations agree on every key but the seed, the length and how the run was computed form
//! one group, named by its method (algorithm, decoupled temperature, α) and by each other key on
//! which the runs being compared differ.

use serde_json::{Map, Value};

use crate::train::TrainConfig;

/// Keys that do not make a different method: the seed, how long (steps, oracle budget), thread
/// count and memory chunking (the same update), and the threshold modes are counted at (a
/// measurement).
const NOT_A_METHOD: [&str; 6] = [
    "seed",
    "steps",
    "max_oracle_calls",
    "threads",
    "learn_chunk_states",
    "mode_threshold",
];
/// The keys the method's own name shows.
const METHOD_KEYS: [&str; 3] = ["algo", "decoupled", "alpha"];

/// Each configuration's group name, in order: its method, then `key=value` for every other key
/// whose value differs among `configs`.
pub fn group_names(configs: &[&TrainConfig]) -> Vec<String> {
    let maps: Vec<Map<String, Value>> = configs
        .iter()
        .map(|c| match serde_json::to_value(c) {
            Ok(Value::Object(m)) => m,
            _ => Map::new(),
        })
        .collect();
    let mut differing: Vec<&String> = maps
        .iter()
        .flat_map(|m| m.keys())
        .filter(|k| !NOT_A_METHOD.contains(&k.as_str()) && !METHOD_KEYS.contains(&k.as_str()))
        .filter(|k| maps.iter().any(|m| m.get(*k) != maps[0].get(*k)))
        .collect();
    differing.sort();
    differing.dedup();
    configs
        .iter()
        .zip(&maps)
        .map(|(config, map)| {
            let mut name = config.method_name();
            for key in &differing {
                let value = match map.get(*key) {
                    // An objective by its components, not as a JSON table.
                    _ if key.as_str() == "objective" => config.objective.label(),
                    Some(Value::String(s)) => s.clone(),
                    Some(v) => v.to_string(),
                    None => "–".into(),
                };
                name.push_str(&format!(" {key}={value}"));
            }
            name
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::Algo;

    fn config(algo: Algo, decoupled: bool, alpha: f64, seed: u64) -> TrainConfig {
        TrainConfig {
            algo,
            decoupled,
            alpha,
            seed,
            ..TrainConfig::default()
        }
    }

    #[test]
    fn seeds_share_a_group_and_methods_do_not() {
        let runs = [
            config(Algo::Tb, false, 1.0, 0),
            config(Algo::Tb, true, 7.0, 1),
            config(Algo::Pcl, true, 10.0, 0),
            config(Algo::Pcl, true, 10.0, 1),
            config(Algo::Pcl, false, 1.0, 0),
        ];
        let names = group_names(&runs.iter().collect::<Vec<_>>());
        assert_eq!(
            names,
            [
                "tb",
                "tb",
                "pcl decoupled α=10",
                "pcl decoupled α=10",
                "pcl α=1"
            ]
        );
    }

    #[test]
    fn any_other_differing_key_is_named() {
        let mut small = config(Algo::Tb, false, 1.0, 0);
        small.max_frags = 5;
        small.steps = 10;
        let mut long = config(Algo::Tb, false, 1.0, 1);
        long.steps = 2000;
        let names = group_names(&[&small, &long]);
        assert_eq!(names, ["tb max_frags=5", "tb max_frags=9"]);
    }

    #[test]
    fn an_objective_is_named_by_its_components() {
        let seh = config(Algo::Tb, false, 1.0, 0);
        let mut qed = config(Algo::Tb, false, 1.0, 1);
        qed.objective = crate::reward::ObjectiveConfig::from_toml(
            "combine = \"sum\"\n[[component]]\nname = \"seh\"\nkind = \"seh\"\n\
             [[component]]\nname = \"qed\"\nkind = \"qed\"\nweight = 2\n",
        )
        .unwrap();
        let names = group_names(&[&seh, &qed]);
        assert_eq!(names, ["tb objective=seh", "tb objective=sum(seh, qed×2)"]);
    }
}
