//! Actions of the fragment MDP (fragment-mdp.md §3): Stop, AddNode, SetEdgeAttr, and their
//! (type, row, col) index in the policy's logits.

/// Which end of an edge (u, v) an attachment is set on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The older node u (SetEdgeAttr columns 0..6).
    U,
    /// The newer node v (SetEdgeAttr columns 6..12).
    V,
}

/// A forward action of the fragment MDP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Action {
    /// End the episode; the current tree is the terminal object.
    Stop,
    /// Attach a new node with fragment `fragment` to node `source` (source 0 on the empty tree creates
    /// the first node).
    AddNode { source: usize, fragment: usize },
    /// Set the attachment of one side of edge row `edge` to stem `stem` of that side's fragment.
    SetEdgeAttr {
        edge: usize,
        side: Side,
        stem: usize,
    },
}

/// The three logit tensors of the policy, in the reference's type order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ActionType {
    Stop = 0,
    AddNode = 1,
    SetEdgeAttr = 2,
}

/// An action as (type, row, col) into the policy's logit tensors (fragment-mdp.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ActionIndex {
    pub kind: ActionType,
    pub row: usize,
    pub col: usize,
}

impl Action {
    /// The (type, row, col) encoding: Stop = (0, 0, 0); AddNode = (1, source, fragment);
    /// SetEdgeAttr = (2, edge, 6 · side + stem).
    pub fn index(self) -> ActionIndex {
        match self {
            Action::Stop => ActionIndex {
                kind: ActionType::Stop,
                row: 0,
                col: 0,
            },
            Action::AddNode { source, fragment } => ActionIndex {
                kind: ActionType::AddNode,
                row: source,
                col: fragment,
            },
            Action::SetEdgeAttr { edge, side, stem } => ActionIndex {
                kind: ActionType::SetEdgeAttr,
                row: edge,
                col: stem + if side == Side::V { super::MAX_STEMS } else { 0 },
            },
        }
    }

    /// The inverse of [`Action::index`]; `None` for a column outside its type's range.
    pub fn from_index(index: ActionIndex) -> Option<Action> {
        let ActionIndex { kind, row, col } = index;
        match kind {
            ActionType::Stop => (row == 0 && col == 0).then_some(Action::Stop),
            ActionType::AddNode => (col < super::NUM_FRAGMENTS).then_some(Action::AddNode {
                source: row,
                fragment: col,
            }),
            ActionType::SetEdgeAttr => {
                (col < 2 * super::MAX_STEMS).then_some(Action::SetEdgeAttr {
                    edge: row,
                    side: if col < super::MAX_STEMS {
                        Side::U
                    } else {
                        Side::V
                    },
                    stem: col % super::MAX_STEMS,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_round_trips() {
        let actions = [
            Action::Stop,
            Action::AddNode {
                source: 3,
                fragment: 71,
            },
            Action::SetEdgeAttr {
                edge: 2,
                side: Side::V,
                stem: 5,
            },
            Action::SetEdgeAttr {
                edge: 0,
                side: Side::U,
                stem: 0,
            },
        ];
        for a in actions {
            assert_eq!(Action::from_index(a.index()), Some(a));
        }
        let set = Action::SetEdgeAttr {
            edge: 1,
            side: Side::V,
            stem: 2,
        };
        assert_eq!(set.index().col, 8);
        assert_eq!(
            Action::from_index(ActionIndex {
                kind: ActionType::AddNode,
                row: 0,
                col: 72
            }),
            None
        );
    }
}
