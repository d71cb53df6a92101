//! Properties over thousands of random rollouts: masks, step, |A(s)|, parents and assembly agree.

use fragflow::env::{
    num_parents, random_trajectory, Action, ActionIndex, ActionType, FragmentMdp, MoleculeBuilder,
    PolicyBatch, State, MAX_STEMS, NUM_FRAGMENTS,
};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Every (type, row, col) of the state's logit tensors, plus rows one past the end, with whether the
/// mask allows it.
fn action_grid(mdp: &FragmentMdp, state: &State) -> Vec<(Action, bool)> {
    let masks = mdp.masks(state);
    let mut grid = vec![(Action::Stop, masks.stop)];
    for row in 0..=masks.add_node.len() {
        for col in 0..NUM_FRAGMENTS {
            let legal = masks.add_node.get(row).is_some_and(|r| r[col]);
            let a = Action::from_index(ActionIndex {
                kind: ActionType::AddNode,
                row,
                col,
            })
            .unwrap();
            grid.push((a, legal));
        }
    }
    for row in 0..=masks.set_edge_attr.len() {
        for col in 0..2 * MAX_STEMS {
            let legal = masks.set_edge_attr.get(row).is_some_and(|r| r[col]);
            let a = Action::from_index(ActionIndex {
                kind: ActionType::SetEdgeAttr,
                row,
                col,
            })
            .unwrap();
            grid.push((a, legal));
        }
    }
    grid
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn masks_step_and_counts_agree(seed in any::<u64>(), max_frags in 1usize..=9) {
        let mdp = FragmentMdp::bengio2021().with_max_frags(max_frags).unwrap();
        let traj = random_trajectory(&mdp, &mut ChaCha8Rng::seed_from_u64(seed));
        for (t, state) in traj.states.iter().enumerate() {
            let mut legal = 0;
            for (action, allowed) in action_grid(&mdp, state) {
                let result = mdp.step(state, action);
                prop_assert_eq!(result.is_ok(), allowed, "state {} action {:?}: {:?}", t, action, result);
                legal += usize::from(allowed);
            }
            prop_assert_eq!(mdp.num_actions(state), legal);
            prop_assert_eq!(mdp.masks(state).count(), legal);
            prop_assert_eq!(mdp.legal_actions(state).len(), legal);
            prop_assert!(legal >= 1);
            prop_assert!(state.num_nodes() <= max_frags);
            if t > 0 {
                prop_assert!(num_parents(state) >= 1, "state {} has no parent", t);
            }
        }
        prop_assert_eq!(num_parents(&State::empty()), 0);
        prop_assert_eq!(*traj.actions.last().unwrap(), Action::Stop);
        let batch = PolicyBatch::new(&mdp, &traj.states);
        let counts: Vec<usize> = traj.states.iter().map(|s| mdp.num_actions(s)).collect();
        prop_assert_eq!(&batch.num_actions, &counts);
    }
}

#[test]
fn thousands_of_terminal_states_assemble() {
    let mdp = FragmentMdp::bengio2021();
    let builder = MoleculeBuilder::new(mdp.library()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for i in 0..3000 {
        let traj = random_trajectory(&mdp, &mut rng);
        if i < 300 {
            // States that may not stop still build (unset attachments count as stem 0) or fail with a
            // typed error; they never panic.
            for state in &traj.states {
                let _ = builder.molecule(state);
            }
        }
        let terminal = traj.terminal();
        assert!(mdp.can_stop(terminal));
        if let Err(e) = builder.canonical_smiles(terminal) {
            panic!("trajectory {i}: {e} ({:?})", terminal);
        }
    }
}

#[test]
fn policy_batch_layout() {
    let mdp = FragmentMdp::bengio2021();
    let s1 = mdp
        .step(
            &State::empty(),
            Action::AddNode {
                source: 0,
                fragment: 65,
            },
        )
        .unwrap();
    let s2 = mdp
        .step(
            &s1,
            Action::AddNode {
                source: 0,
                fragment: 9,
            },
        )
        .unwrap();
    let s3 = mdp
        .step(
            &s2,
            Action::from_index(ActionIndex {
                kind: ActionType::SetEdgeAttr,
                row: 0,
                col: 8,
            })
            .unwrap(),
        )
        .unwrap();
    let batch = PolicyBatch::new(&mdp, &[State::empty(), s3]);
    assert_eq!(batch.num_graphs, 2);
    assert_eq!(batch.node_offsets, vec![0, 1, 3]);
    assert_eq!(batch.batch, vec![0, 1, 1]);
    // Dummy row of the empty tree, then one-hot fragments.
    assert_eq!(batch.x[72], 1.0);
    assert_eq!(batch.x[73 + 65], 1.0);
    assert_eq!(batch.x[2 * 73 + 9], 1.0);
    // One undirected edge (global nodes 1, 2): columns u→v then v→u.
    assert_eq!(batch.edge_index, vec![1, 2, 2, 1]);
    // u side unset (slot 0), v side stem 2 (slot 3); reversed on the second column.
    let row = |c: usize| batch.edge_attr[c * 14..(c + 1) * 14].to_vec();
    let mut expect = vec![0.0; 14];
    expect[0] = 1.0;
    expect[7 + 3] = 1.0;
    assert_eq!(row(0), expect);
    let mut expect = vec![0.0; 14];
    expect[3] = 1.0;
    expect[7] = 1.0;
    assert_eq!(row(1), expect);
    assert_eq!(batch.stop_mask, vec![0.0, 0.0]);
    assert_eq!(batch.set_edge_attr_mask.iter().sum::<f32>(), 6.0);
    assert_eq!(batch.num_actions, vec![72, 144 + 6]);
    assert_eq!(batch.cond.len(), 64);
}
