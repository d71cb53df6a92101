//! FragmentMdp: which actions are legal in a state, the transition, and validated trees
//! (fragment-mdp.md §2-4).

use std::sync::Arc;

use super::{
    Action, Edge, EnvError, FragmentLibrary, IllegalAction, Side, State, MAX_FRAGS, NUM_FRAGMENTS,
};

/// The fragment-tree MDP: a fragment library and a maximum number of fragments per molecule.
///
/// All the semantics of fragment-mdp.md §3-4 live here: which actions are legal in a state and what
/// they do. [`FragmentMdp::masks`] and [`FragmentMdp::num_actions`] (masks.rs) describe the same legal
/// set, and tests check that the three agree.
#[derive(Debug, Clone)]
pub struct FragmentMdp {
    library: Arc<FragmentLibrary>,
    max_frags: usize,
    /// The fragments AddNode may add: all of the library, or a subset (small MDPs whose states can
    /// be enumerated). The action space keeps its 72 columns; the others are masked.
    allowed: [bool; NUM_FRAGMENTS],
}

impl FragmentMdp {
    /// The paper's MDP: the Bengio et al. 72-fragment library, at most 9 fragments.
    pub fn bengio2021() -> Self {
        FragmentMdp {
            library: Arc::new(FragmentLibrary::bengio2021().clone()),
            max_frags: MAX_FRAGS,
            allowed: [true; NUM_FRAGMENTS],
        }
    }

    /// The same MDP restricted to the given fragments (distinct library indices).
    pub fn with_fragments(mut self, fragments: &[usize]) -> Result<Self, EnvError> {
        let mut allowed = [false; NUM_FRAGMENTS];
        for &f in fragments {
            if f >= self.library.len() || allowed[f] {
                return Err(EnvError::BadFragmentSubset {
                    given: fragments.to_vec(),
                    len: self.library.len(),
                });
            }
            allowed[f] = true;
        }
        if fragments.is_empty() {
            return Err(EnvError::BadFragmentSubset {
                given: Vec::new(),
                len: self.library.len(),
            });
        }
        self.allowed = allowed;
        Ok(self)
    }

    /// Whether AddNode may add `fragment`.
    pub fn allows(&self, fragment: usize) -> bool {
        self.allowed.get(fragment).copied().unwrap_or(false)
    }

    /// The number of fragments AddNode may add (72 for the paper's MDP).
    pub fn num_allowed(&self) -> usize {
        self.allowed.iter().filter(|&&a| a).count()
    }

    /// The AddNode mask row of a node that can grow.
    pub(crate) fn allowed_row(&self) -> [bool; NUM_FRAGMENTS] {
        self.allowed
    }

    /// The same MDP with at most `max_frags` fragments (1..=9; the network layout assumes at most 9).
    pub fn with_max_frags(mut self, max_frags: usize) -> Result<Self, EnvError> {
        if !(1..=MAX_FRAGS).contains(&max_frags) {
            return Err(EnvError::BadMaxFrags {
                given: max_frags,
                max: MAX_FRAGS,
            });
        }
        self.max_frags = max_frags;
        Ok(self)
    }

    pub fn library(&self) -> &FragmentLibrary {
        &self.library
    }

    pub fn max_frags(&self) -> usize {
        self.max_frags
    }

    /// Number of stems of the fragment at `node`.
    pub fn stems_of(&self, state: &State, node: usize) -> usize {
        self.library.num_stems(usize::from(state.frags[node]))
    }

    /// AddNode on `node` is legal iff the tree has room and the node has fewer edges than stems.
    pub fn can_grow(&self, state: &State, node: usize) -> bool {
        state.num_nodes() < self.max_frags && state.degree(node) < self.stems_of(state, node)
    }

    /// Stop is legal iff the tree is non-empty and every attachment is set (min_frags = 0).
    pub fn can_stop(&self, state: &State) -> bool {
        !state.is_empty() && !state.has_pending_attachment()
    }

    /// Checks `action` against the rules of fragment-mdp.md §3-4, saying why it is illegal.
    pub fn check(&self, state: &State, action: Action) -> Result<(), IllegalAction> {
        let illegal = |reason: String| Err(IllegalAction { action, reason });
        let n = state.num_nodes();
        match action {
            Action::Stop => {
                if state.is_empty() {
                    return illegal("the tree is empty".into());
                }
                if state.has_pending_attachment() {
                    return illegal("an edge has an unset attachment".into());
                }
            }
            Action::AddNode { source, fragment } => {
                if fragment >= self.library.len() {
                    return illegal(format!(
                        "fragment {fragment} is not in the library of {}",
                        self.library.len()
                    ));
                }
                if !self.allows(fragment) {
                    return illegal(format!(
                        "fragment {fragment} is not in this MDP's fragment subset"
                    ));
                }
                if n == 0 {
                    if source != 0 {
                        return illegal("on the empty tree the only row is 0".into());
                    }
                } else if source >= n {
                    return illegal(format!("node {source} does not exist ({n} nodes)"));
                } else if n >= self.max_frags {
                    return illegal(format!("the tree already has {n} fragments"));
                } else if !self.can_grow(state, source) {
                    return illegal(format!(
                        "node {source} already has as many edges as stems ({})",
                        self.stems_of(state, source)
                    ));
                }
            }
            Action::SetEdgeAttr { edge, side, stem } => {
                let Some(e) = state.edges.get(edge) else {
                    return illegal(format!(
                        "edge row {edge} does not exist ({} edges)",
                        state.edges.len()
                    ));
                };
                let (node, current) = match side {
                    Side::U => (usize::from(e.u), e.u_attach),
                    Side::V => (usize::from(e.v), e.v_attach),
                };
                if current.is_some() {
                    return illegal(format!("the attachment of node {node} is already set"));
                }
                let stems = self.stems_of(state, node);
                if stem >= stems {
                    return illegal(format!("node {node}'s fragment has {stems} stems"));
                }
                if state.used_stems(node) & (1 << stem) != 0 {
                    return illegal(format!("stem {stem} of node {node} is already used"));
                }
            }
        }
        Ok(())
    }

    /// Applies a legal action. Stop returns the state itself (the terminal object).
    pub fn step(&self, state: &State, action: Action) -> Result<State, IllegalAction> {
        self.check(state, action)?;
        let mut next = state.clone();
        match action {
            Action::Stop => {}
            Action::AddNode { source, fragment } => {
                let new = next.frags.len();
                next.frags.push(fragment as u8);
                if new > 0 {
                    // Edge order is lexicographic in (u, v) and v = new is the largest label, so the new
                    // edge goes after every edge whose u is at most `source`.
                    let at = next.edges.partition_point(|e| usize::from(e.u) <= source);
                    next.edges.insert(
                        at,
                        Edge {
                            u: source as u8,
                            v: new as u8,
                            u_attach: None,
                            v_attach: None,
                        },
                    );
                }
            }
            Action::SetEdgeAttr { edge, side, stem } => {
                let e = &mut next.edges[edge];
                match side {
                    Side::U => e.u_attach = Some(stem as u8),
                    Side::V => e.v_attach = Some(stem as u8),
                }
            }
        }
        Ok(next)
    }

    /// Every legal action, in (type, row, col) order.
    pub fn legal_actions(&self, state: &State) -> Vec<Action> {
        let mut out = Vec::new();
        if self.can_stop(state) {
            out.push(Action::Stop);
        }
        let rows = if state.is_empty() {
            1
        } else {
            state.num_nodes()
        };
        for source in 0..rows {
            if state.is_empty() || self.can_grow(state, source) {
                out.extend(
                    (0..self.library.len())
                        .filter(|&f| self.allows(f))
                        .map(|fragment| Action::AddNode { source, fragment }),
                );
            }
        }
        for (edge, e) in state.edges.iter().enumerate() {
            for (side, node, attach) in [(Side::U, e.u, e.u_attach), (Side::V, e.v, e.v_attach)] {
                if attach.is_some() {
                    continue;
                }
                let node = usize::from(node);
                let used = state.used_stems(node);
                out.extend(
                    (0..self.stems_of(state, node))
                        .filter(|k| used & (1 << k) == 0)
                        .map(|stem| Action::SetEdgeAttr { edge, side, stem }),
                );
            }
        }
        out
    }

    /// Builds a state from fragment indices and edges (a, b, stem on a's side, stem on b's side),
    /// checking that it is a tree the MDP can hold: known fragments, existing nodes and stems, no stem
    /// used twice, n - 1 edges connecting all nodes.
    pub fn tree(
        &self,
        frags: &[usize],
        edges: &[(usize, usize, Option<usize>, Option<usize>)],
    ) -> Result<State, EnvError> {
        let n = frags.len();
        if n > self.max_frags {
            return Err(EnvError::TooManyFragments {
                num_nodes: n,
                max: self.max_frags,
            });
        }
        for &f in frags {
            if f >= self.library.len() {
                return Err(EnvError::UnknownFragment {
                    index: f,
                    len: self.library.len(),
                });
            }
            if !self.allows(f) {
                return Err(EnvError::FragmentOutsideSubset { index: f });
            }
        }
        let mut state = State {
            frags: frags.iter().map(|&f| f as u8).collect(),
            edges: Vec::with_capacity(edges.len()),
        };
        for &(a, b, a_stem, b_stem) in edges {
            for node in [a, b] {
                if node >= n {
                    return Err(EnvError::NoSuchNode {
                        a,
                        b,
                        node,
                        num_nodes: n,
                    });
                }
            }
            if a == b {
                return Err(EnvError::NotATree(format!("self-loop on node {a}")));
            }
            for (node, stem) in [(a, a_stem), (b, b_stem)] {
                if let Some(stem) = stem {
                    let stems = self.stems_of(&state, node);
                    if stem >= stems {
                        return Err(EnvError::NoSuchStem {
                            fragment: frags[node],
                            stem,
                            stems,
                        });
                    }
                }
            }
            let (u, v, u_attach, v_attach) = if a < b {
                (a, b, a_stem, b_stem)
            } else {
                (b, a, b_stem, a_stem)
            };
            if state.edge_row(u, v).is_some() {
                return Err(EnvError::NotATree(format!("edge ({u}, {v}) appears twice")));
            }
            state.edges.push(Edge {
                u: u as u8,
                v: v as u8,
                u_attach: u_attach.map(|s| s as u8),
                v_attach: v_attach.map(|s| s as u8),
            });
        }
        if n > 0 && state.edges.len() != n - 1 {
            return Err(EnvError::NotATree(format!(
                "{n} nodes need {} edges, got {}",
                n - 1,
                state.edges.len()
            )));
        }
        if n == 0 && !state.edges.is_empty() {
            return Err(EnvError::NotATree("edges without nodes".into()));
        }
        if !is_connected(&state) {
            return Err(EnvError::NotATree("the nodes are not all connected".into()));
        }
        for node in 0..n {
            let mut seen = 0u8;
            for stem in state.edges.iter().filter_map(|e| e.attach_of(node)) {
                if seen & (1 << stem) != 0 {
                    return Err(EnvError::StemUsedTwice {
                        node,
                        stem: usize::from(stem),
                    });
                }
                seen |= 1 << stem;
            }
            if state.degree(node) > self.stems_of(&state, node) {
                return Err(EnvError::NotATree(format!(
                    "node {node} has more edges than its fragment has stems"
                )));
            }
        }
        state.edges.sort_by_key(|e| (e.u, e.v));
        Ok(state)
    }
}

fn is_connected(state: &State) -> bool {
    let n = state.num_nodes();
    if n == 0 {
        return true;
    }
    let mut reached = vec![false; n];
    let mut stack = vec![0usize];
    reached[0] = true;
    while let Some(node) = stack.pop() {
        for e in state.edges.iter().filter(|e| e.touches(node)) {
            let other = usize::from(if usize::from(e.u) == node { e.v } else { e.u });
            if !reached[other] {
                reached[other] = true;
                stack.push(other);
            }
        }
    }
    reached.into_iter().all(|r| r)
}
