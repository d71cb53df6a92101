//! fragment-mdp.md §10: 1-phenylpiperidin-4-ol from benzene, piperidine and O, state by state.

use fragflow::env::{
    num_parents, temperature_divisor, Action, ActionIndex, ActionType, FragmentMdp,
    MoleculeBuilder, State,
};

fn act(kind: ActionType, row: usize, col: usize) -> Action {
    Action::from_index(ActionIndex { kind, row, col }).unwrap()
}

#[test]
fn the_spec_worked_example_counts_state_by_state() {
    use ActionType::*;
    let mdp = FragmentMdp::bengio2021();
    let actions = [
        act(AddNode, 0, 65),
        act(AddNode, 0, 9),
        act(SetEdgeAttr, 0, 0),
        act(SetEdgeAttr, 0, 8),
        act(AddNode, 1, 43),
        act(SetEdgeAttr, 1, 6),
        act(SetEdgeAttr, 1, 0),
        act(Stop, 0, 0),
    ];
    // (Stop, Add, Set, |A|, ln|A| to 4 places, n_back of the state) for s0..s7, from the spec's table.
    let table: [(usize, usize, usize, usize, f64, Option<usize>); 8] = [
        (0, 72, 0, 72, 4.2767, None),
        (1, 72, 0, 73, 4.2905, Some(1)),
        (0, 144, 9, 153, 5.0304, Some(2)),
        (0, 144, 3, 147, 4.9904, Some(1)),
        (1, 144, 0, 145, 4.9767, Some(2)),
        (0, 144, 3, 147, 4.9904, Some(3)),
        (0, 144, 2, 146, 4.9836, Some(3)),
        (1, 144, 0, 145, 4.9767, Some(4)),
    ];
    let mut state = State::empty();
    let mut log_pb = 0.0;
    for (t, (&action, &(stop, add, set, total, ln, n_back))) in
        actions.iter().zip(&table).enumerate()
    {
        let masks = mdp.masks(&state);
        let ones = |rows: &[bool]| rows.iter().filter(|&&b| b).count();
        assert_eq!(usize::from(masks.stop), stop, "s{t} Stop");
        assert_eq!(
            masks.add_node.iter().map(|r| ones(r)).sum::<usize>(),
            add,
            "s{t} AddNode"
        );
        assert_eq!(
            masks.set_edge_attr.iter().map(|r| ones(r)).sum::<usize>(),
            set,
            "s{t} SetEdgeAttr"
        );
        assert_eq!(mdp.num_actions(&state), total, "s{t} |A|");
        assert!(
            (temperature_divisor(total) - ln).abs() < 5e-5,
            "s{t} divisor"
        );
        assert_eq!(n_back, (t > 0).then(|| num_parents(&state)), "s{t} n_back");
        if t > 0 {
            log_pb -= (num_parents(&state) as f64).ln();
        }
        state = mdp
            .step(&state, action)
            .unwrap_or_else(|e| panic!("s{t}: {e}"));
    }
    assert!((log_pb - -144f64.ln()).abs() < 1e-12);
    assert!((log_pb - -4.96981).abs() < 1e-5);
    let builder = MoleculeBuilder::new(mdp.library()).unwrap();
    assert_eq!(builder.bonds(&state), vec![(0, 9), (6, 12)]);
    let (mol, smiles) = builder.canonical_smiles(&state).unwrap();
    assert_eq!(smiles, "OC1CCN(c2ccccc2)CC1");
    assert_eq!(mol.num_atoms(), 13);
}

#[test]
fn edge_rows_follow_lexicographic_order_not_creation_order() {
    // Edges created (0,1), (1,2), (0,3), (2,4), (0,5), (1,6) are enumerated
    // (0,1), (0,3), (0,5), (1,2), (1,6), (2,4) (fragment-mdp.md §2). Benzene has room for all of them.
    let mdp = FragmentMdp::bengio2021();
    let mut s = State::empty();
    for source in [0, 0, 1, 0, 2, 0, 1] {
        s = mdp
            .step(
                &s,
                Action::AddNode {
                    source,
                    fragment: 65,
                },
            )
            .unwrap();
    }
    let order: Vec<(u8, u8)> = s.edges().iter().map(|e| (e.u, e.v)).collect();
    assert_eq!(order, [(0, 1), (0, 3), (0, 5), (1, 2), (1, 6), (2, 4)]);
}
