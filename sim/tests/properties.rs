//! Property tests over random walks on every embedded instance.

use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};

use pace_sim::{Problem, State};
use proptest::prelude::*;

fn hash_of(s: &State) -> u64 {
    let mut h = DefaultHasher::new();
    s.hash(&mut h);
    h.finish()
}

fn all_instances() -> Vec<(String, u64)> {
    Problem::instance_names()
}

/// Walks `len` random valid steps (choices taken modulo the number of valid actions) and
/// checks the invariants at every state on the way.
fn walk(problem: &Problem, choices: &[u16], invalid_probe: &[u16]) -> Result<(), TestCaseError> {
    let mut state = problem.initial_state();
    for &c in choices {
        // The observation text parses back to the same observable state.
        let text = problem.observation_text(&state);
        let parsed = problem
            .parse_observation(&text)
            .map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
        prop_assert!(
            parsed.same_observable(&state),
            "observation round trip differs"
        );
        let reparsed = problem.observation_text(&parsed);
        prop_assert_eq!(reparsed, text);

        // Hashing agrees with equality on a clone.
        let copy = state.clone();
        prop_assert_eq!(&copy, &state);
        prop_assert_eq!(hash_of(&copy), hash_of(&state));
        prop_assert_eq!(copy.fingerprint(), state.fingerprint());

        // An action that is not valid changes nothing and is an error.
        let valid = problem.valid_actions(&state);
        let mut other = problem.initial_state();
        for &p in invalid_probe.iter().take(3) {
            let candidates = problem.valid_actions(&other);
            let a = candidates[p as usize % candidates.len()];
            if !valid.contains(&a) {
                let before = state.clone();
                prop_assert!(problem.step(&mut state, &a).is_err());
                prop_assert_eq!(&state, &before);
                prop_assert!(!problem.is_valid(&state, &a));
            }
            if problem.step(&mut other, &a).is_err() {
                break;
            }
        }

        // Action strings round-trip through the parser: every valid action's text parses
        // back to that action.
        for a in &valid {
            let text = problem.action_text(a);
            let back = problem
                .parse_action(&state, &text)
                .map_err(|e| TestCaseError::fail(format!("{text:?}: {e}")))?;
            prop_assert_eq!(&back, a, "{}", text);
        }

        // predict equals step.
        let action = valid[c as usize % valid.len()];
        prop_assert!(problem.is_valid(&state, &action));
        let predicted = problem.predict(&state, &action).unwrap();
        let outcome = problem.step(&mut state, &action).unwrap();
        prop_assert_eq!(&predicted, &state);
        prop_assert_eq!(outcome.done, problem.is_goal(&state));
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn random_walks_keep_invariants_on_every_instance(
        choices in proptest::collection::vec(any::<u16>(), 1..60),
        probe in proptest::collection::vec(any::<u16>(), 3),
    ) {
        for (task, seed) in all_instances() {
            let problem = Problem::load_instance(&task, Some(seed)).unwrap();
            walk(&problem, &choices, &probe)?;
        }
    }
}

#[test]
fn action_texts_parse_back_exactly_and_tolerantly() {
    for (task, seed) in all_instances() {
        let problem = Problem::load_instance(&task, Some(seed)).unwrap();
        let state = problem.initial_state();
        for a in problem.valid_actions(&state) {
            let text = problem.action_text(&a);
            assert_eq!(problem.parse_action(&state, &text).unwrap(), a);
            let sloppy = format!("  {}. ", text.to_uppercase().replace(' ', "   "));
            assert_eq!(problem.parse_action_tolerant(&state, &sloppy).unwrap(), a);
            assert!(problem.parse_action(&state, &sloppy).is_err());
        }
        let err = problem.parse_action(&state, "Juggle robot1").unwrap_err();
        assert_eq!(
            err.feedback(),
            "The action 'Juggle robot1' is not valid. Please provide a valid action."
        );
    }
}
