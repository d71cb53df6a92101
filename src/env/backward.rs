//! The uniform backward policy of trajectory balance: the number of parents of a state.

use super::State;

/// n_back(s): the number of parents of `state` under the uniform backward policy of trajectory balance,
/// counted without isomorphism merging (fragment-mdp.md §8):
///
///   n_back(s) = #set attachments + #leaves whose only edge has no attachment set + [n = 1].
///
/// A parent is reached by un-setting one attachment, removing an attribute-free leaf, or removing the
/// last node. The empty tree has no parents (0). log P_B of the transition into s is −ln max(1, n_back(s)).
pub fn num_parents(state: &State) -> usize {
    let edges = state.edges();
    let set_attachments: usize = edges
        .iter()
        .map(|e| usize::from(e.u_attach.is_some()) + usize::from(e.v_attach.is_some()))
        .sum();
    let bare_leaves = (0..state.num_nodes())
        .filter(|&node| {
            let mut at_node = edges.iter().filter(|e| e.touches(node));
            matches!((at_node.next(), at_node.next()), (Some(e), None) if e.has_no_attachment())
        })
        .count();
    set_attachments + bare_leaves + usize::from(state.num_nodes() == 1)
}
