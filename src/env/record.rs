//! The JSON interchange of trees and actions, in the golden files' format (shared/golden/README.md):
//! `frags` (fragment indices of nodes 0..n-1), `edges` (`{a, b, a_stem, b_stem, a_atom, b_atom}`, a < b)
//! and `actions` (`["AddNode", source, frag]`, `["SetEdgeAttr", a, b, node, stem]`, `["Stop"]`).

use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use super::{Action, EnvError, FragmentMdp, Side, State};

/// One edge of a tree record; `*_stem` indexes the fragment's stem list, `*_atom` is the stem's atom
/// index inside the fragment (optional on input, checked when given).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeRecord {
    pub a: usize,
    pub b: usize,
    #[serde(default)]
    pub a_stem: Option<usize>,
    #[serde(default)]
    pub b_stem: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a_atom: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b_atom: Option<usize>,
}

/// A tree as fragment indices and edges.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TreeRecord {
    pub frags: Vec<usize>,
    pub edges: Vec<EdgeRecord>,
}

impl TreeRecord {
    /// The record of a state, edges in edge order, with their stem atoms.
    pub fn from_state(mdp: &FragmentMdp, state: &State) -> Self {
        let lib = mdp.library();
        let atom = |node: u8, stem: Option<u8>| {
            stem.map(|k| {
                usize::from(
                    lib.fragments()[usize::from(state.frags()[usize::from(node)])].stems
                        [usize::from(k)],
                )
            })
        };
        TreeRecord {
            frags: state.frags().iter().map(|&f| usize::from(f)).collect(),
            edges: state
                .edges()
                .iter()
                .map(|e| EdgeRecord {
                    a: usize::from(e.u),
                    b: usize::from(e.v),
                    a_stem: e.u_attach.map(usize::from),
                    b_stem: e.v_attach.map(usize::from),
                    a_atom: atom(e.u, e.u_attach),
                    b_atom: atom(e.v, e.v_attach),
                })
                .collect(),
        }
    }

    /// The state this record describes, validated as a tree of the MDP (atoms checked when given).
    pub fn to_state(&self, mdp: &FragmentMdp) -> Result<State, EnvError> {
        let edges: Vec<_> = self
            .edges
            .iter()
            .map(|e| (e.a, e.b, e.a_stem, e.b_stem))
            .collect();
        let state = mdp.tree(&self.frags, &edges)?;
        let lib = mdp.library();
        for e in &self.edges {
            for (field, node, stem, atom) in [
                ("a_atom", e.a, e.a_stem, e.a_atom),
                ("b_atom", e.b, e.b_stem, e.b_atom),
            ] {
                if let (Some(stem), Some(given)) = (stem, atom) {
                    let fragment = self.frags[node];
                    let actual = usize::from(lib.fragments()[fragment].stems[stem]);
                    if actual != given {
                        return Err(EnvError::AtomMismatch {
                            a: e.a,
                            b: e.b,
                            field,
                            given,
                            stem,
                            fragment,
                            atom: actual,
                        });
                    }
                }
            }
        }
        Ok(state)
    }
}

/// One action in the golden files' notation, which names edges by their nodes rather than their row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "Value", into = "Value")]
pub enum ActionRecord {
    Stop,
    AddNode {
        source: usize,
        frag: usize,
    },
    SetEdgeAttr {
        a: usize,
        b: usize,
        node: usize,
        stem: usize,
    },
}

impl ActionRecord {
    /// The record of `action` taken in `state`.
    pub fn from_action(state: &State, action: Action) -> Self {
        match action {
            Action::Stop => ActionRecord::Stop,
            Action::AddNode { source, fragment } => ActionRecord::AddNode {
                source,
                frag: fragment,
            },
            Action::SetEdgeAttr { edge, side, stem } => {
                let e = state.edges()[edge];
                let (a, b) = (usize::from(e.u), usize::from(e.v));
                ActionRecord::SetEdgeAttr {
                    a,
                    b,
                    node: if side == Side::U { a } else { b },
                    stem,
                }
            }
        }
    }

    /// The action this record names in `state` (edge (a, b) looked up in the current edge order).
    pub fn to_action(self, state: &State) -> Result<Action, EnvError> {
        Ok(match self {
            ActionRecord::Stop => Action::Stop,
            ActionRecord::AddNode { source, frag } => Action::AddNode {
                source,
                fragment: frag,
            },
            ActionRecord::SetEdgeAttr { a, b, node, stem } => {
                let bad = |reason: String| EnvError::BadActionRecord {
                    record: Value::from(self).to_string(),
                    reason,
                };
                let edge = state
                    .edge_row(a, b)
                    .ok_or_else(|| bad(format!("the tree has no edge ({a}, {b})")))?;
                let side = if node == a.min(b) {
                    Side::U
                } else if node == a.max(b) {
                    Side::V
                } else {
                    return Err(bad(format!("node {node} is not an end of edge ({a}, {b})")));
                };
                Action::SetEdgeAttr { edge, side, stem }
            }
        })
    }
}

impl From<ActionRecord> for Value {
    fn from(record: ActionRecord) -> Value {
        match record {
            ActionRecord::Stop => json!(["Stop"]),
            ActionRecord::AddNode { source, frag } => json!(["AddNode", source, frag]),
            ActionRecord::SetEdgeAttr { a, b, node, stem } => {
                json!(["SetEdgeAttr", a, b, node, stem])
            }
        }
    }
}

impl TryFrom<Value> for ActionRecord {
    type Error = String;

    fn try_from(value: Value) -> Result<Self, String> {
        let items = value
            .as_array()
            .ok_or_else(|| format!("an action is a JSON array, got {value}"))?;
        let name = items.first().and_then(Value::as_str).unwrap_or_default();
        let numbers: Vec<usize> = items[1.min(items.len())..]
            .iter()
            .map(|v| v.as_u64().and_then(|n| usize::try_from(n).ok()))
            .collect::<Option<_>>()
            .ok_or_else(|| format!("action {value}: arguments must be non-negative integers"))?;
        match (name, numbers.as_slice()) {
            ("Stop", []) => Ok(ActionRecord::Stop),
            ("AddNode", &[source, frag]) => Ok(ActionRecord::AddNode { source, frag }),
            ("SetEdgeAttr", &[a, b, node, stem]) => {
                Ok(ActionRecord::SetEdgeAttr { a, b, node, stem })
            }
            _ => Err(format!(
                "unknown action {value}: expected [\"Stop\"], [\"AddNode\", source, frag] or \
                 [\"SetEdgeAttr\", a, b, node, stem]"
            )),
        }
    }
}

impl FragmentMdp {
    /// Replays golden-format actions from s0. Returns the state each action was taken in (s_0..s_{T})
    /// and the final state (s_T itself when the last action is Stop). Stop anywhere but last is an error.
    pub fn replay(&self, records: &[ActionRecord]) -> Result<(Vec<State>, State), EnvError> {
        let mut states = Vec::with_capacity(records.len());
        let mut state = State::empty();
        for (t, &record) in records.iter().enumerate() {
            if record == ActionRecord::Stop && t + 1 != records.len() {
                return Err(EnvError::StopNotLast {
                    index: t,
                    len: records.len(),
                });
            }
            let action = record.to_action(&state)?;
            let next = self.step(&state, action)?;
            states.push(std::mem::replace(&mut state, next));
        }
        Ok((states, state))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_records_parse_and_print() {
        for text in [
            r#"["Stop"]"#,
            r#"["AddNode",0,65]"#,
            r#"["SetEdgeAttr",0,1,1,2]"#,
        ] {
            let record: ActionRecord = serde_json::from_str(text).unwrap();
            assert_eq!(serde_json::to_string(&record).unwrap(), text);
        }
        for bad in [
            r#"["Jump"]"#,
            r#"["AddNode",0]"#,
            r#"["AddNode",-1,3]"#,
            r#"{"AddNode":1}"#,
            "[]",
        ] {
            assert!(serde_json::from_str::<ActionRecord>(bad).is_err(), "{bad}");
        }
    }
}
