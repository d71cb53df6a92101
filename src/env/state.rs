//! State: a fragment tree (nodes, and edges in lexicographic order with their attachments).

/// One undirected edge (u, v) of a tree, u < v, with the stem chosen on each side once set.
///
/// `u_attach` indexes the stem list of node u's fragment, `v_attach` that of node v's; `None` means the
/// attachment has not been chosen yet (the reference's absent `"{u}_attach"` attribute).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Edge {
    pub u: u8,
    pub v: u8,
    pub u_attach: Option<u8>,
    pub v_attach: Option<u8>,
}

impl Edge {
    /// The attachment on `node`'s side of this edge, if `node` is one of its ends and it is set.
    pub fn attach_of(&self, node: usize) -> Option<u8> {
        if usize::from(self.u) == node {
            self.u_attach
        } else if usize::from(self.v) == node {
            self.v_attach
        } else {
            None
        }
    }

    pub fn touches(&self, node: usize) -> bool {
        usize::from(self.u) == node || usize::from(self.v) == node
    }

    pub fn is_complete(&self) -> bool {
        self.u_attach.is_some() && self.v_attach.is_some()
    }

    pub fn has_no_attachment(&self) -> bool {
        self.u_attach.is_none() && self.v_attach.is_none()
    }
}

/// A state of the MDP: a tree of fragment nodes labelled 0..n-1.
///
/// Edges are kept in the reference's canonical edge order, lexicographic in (u, v): all children of node
/// 0, then those of node 1, and so on. Edge row i of the SetEdgeAttr logits is `edges()[i]`; rows shift
/// when a child is added to an earlier node.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash)]
pub struct State {
    pub(super) frags: Vec<u8>,
    pub(super) edges: Vec<Edge>,
}

impl State {
    /// The initial state s0: the empty tree.
    pub fn empty() -> Self {
        State::default()
    }

    pub fn num_nodes(&self) -> usize {
        self.frags.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frags.is_empty()
    }

    /// Fragment index of each node, in node order.
    pub fn frags(&self) -> &[u8] {
        &self.frags
    }

    /// Edges in edge-row order.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// Number of edges at `node`, whether or not their attachments are set.
    pub fn degree(&self, node: usize) -> usize {
        self.edges.iter().filter(|e| e.touches(node)).count()
    }

    /// Bit k is set iff stem k of `node` is used by a *set* attachment (pending ones reserve nothing).
    pub fn used_stems(&self, node: usize) -> u8 {
        self.edges
            .iter()
            .filter_map(|e| e.attach_of(node))
            .fold(0, |m, k| m | (1 << k))
    }

    /// True iff some edge still has an unset attachment (then Stop is illegal).
    pub fn has_pending_attachment(&self) -> bool {
        !self.edges.iter().all(Edge::is_complete)
    }

    /// Row of edge (u, v) in the edge order, if it exists.
    pub fn edge_row(&self, u: usize, v: usize) -> Option<usize> {
        let (u, v) = (u.min(v), u.max(v));
        self.edges
            .iter()
            .position(|e| usize::from(e.u) == u && usize::from(e.v) == v)
    }
}
