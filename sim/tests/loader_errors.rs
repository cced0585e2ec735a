//! Bad input gets a clear error that says where: file, line, column, field.

use std::sync::Arc;

use pace_sim::{Domain, LoadError, Problem, robotouille_domain};

const GOOD_ENV: &str = include_str!("../data/robotouille/base/synchronous/0_cheese_sandwich.json");
const GOOD_DOMAIN: &str = include_str!("../data/robotouille/domain/robotouille.json");

#[test]
fn malformed_json_names_file_line_column_and_field() {
    let broken = GOOD_ENV.replacen("\"x\": 0", "\"x\": \"zero\"", 1);
    let err = Problem::from_env_json(robotouille_domain(), "kitchen.json", &broken).unwrap_err();
    match &err {
        LoadError::Json {
            file,
            line,
            column,
            field,
            ..
        } => {
            assert_eq!(file, "kitchen.json");
            assert!(*line > 1 && *column > 0);
            assert!(
                field.starts_with("stations[") && field.ends_with(".x"),
                "{field}"
            );
        }
        other => panic!("unexpected {other:?}"),
    }
    let text = err.to_string();
    assert!(text.starts_with("kitchen.json:"), "{text}");

    let truncated = &GOOD_ENV[..GOOD_ENV.len() / 2];
    let err = Problem::from_env_json(robotouille_domain(), "half.json", truncated).unwrap_err();
    assert!(matches!(err, LoadError::Json { .. }), "{err}");

    let missing = GOOD_ENV.replacen("\"goal_description\"", "\"goal_text\"", 1);
    let err = Problem::from_env_json(robotouille_domain(), "k.json", &missing).unwrap_err();
    assert!(err.to_string().contains("goal_description"), "{err}");
}

#[test]
fn unknown_predicate_in_domain_is_named_with_its_place() {
    let broken = GOOD_DOMAIN.replacen("\"predicate\": \"vacant\"", "\"predicate\": \"vacantt\"", 1);
    let err = Domain::from_json("d.json", &broken).unwrap_err();
    match err {
        LoadError::UnknownPredicate { name, used_in, .. } => {
            assert_eq!(name, "vacantt");
            assert!(
                used_in.contains("`move`") && used_in.contains("precons"),
                "{used_in}"
            );
        }
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn unknown_object_type_and_effect_type_are_named() {
    let broken = GOOD_DOMAIN.replacen(
        "\"param_types\": [\"station\"]",
        "\"param_types\": [\"statoin\"]",
        1,
    );
    let err = Domain::from_json("d.json", &broken).unwrap_err();
    assert!(
        matches!(&err, LoadError::UnknownObjectType { name, .. } if name == "statoin"),
        "{err}"
    );

    let broken = GOOD_DOMAIN.replacen("\"type\": \"delayed\"", "\"type\": \"eventually\"", 1);
    let err = Domain::from_json("d.json", &broken).unwrap_err();
    assert!(
        matches!(&err, LoadError::UnknownEffectType { name, .. } if name == "eventually"),
        "{err}"
    );
}

#[test]
fn unknown_predicate_in_environment_is_named() {
    let broken = GOOD_ENV.replacen(
        "\"goal\": [",
        "\"goal\": [{\"predicate\": \"is_tasty\", \"args\": [\"bread\"], \"ids\": [1]},",
        1,
    );
    let err = Problem::from_env_json(robotouille_domain(), "k.json", &broken).unwrap_err();
    assert!(
        matches!(&err, LoadError::UnknownPredicate { name, used_in, .. } if name == "is_tasty" && used_in == "goal[0]"),
        "{err}"
    );

    let unknown_kind = GOOD_ENV.replacen("\"name\": \"cheese\"", "\"name\": \"chese\"", 1);
    let err = Problem::from_env_json(robotouille_domain(), "k.json", &unknown_kind).unwrap_err();
    assert!(
        matches!(&err, LoadError::UnknownPredicate { name, .. } if name == "ischese"),
        "{err}"
    );
}

#[test]
fn a_goal_that_can_never_be_bound_is_reported_at_load() {
    // Ask for three different breads in a kitchen with two.
    let broken = GOOD_ENV.replacen(
        "\"goal\": [",
        "\"goal\": [{\"predicate\": \"clear\", \"args\": [\"bread\"], \"ids\": [97]}, {\"predicate\": \"clear\", \"args\": [\"bread\"], \"ids\": [98]}, {\"predicate\": \"clear\", \"args\": [\"bread\"], \"ids\": [99]},",
        1,
    );
    let err = Problem::from_env_json(robotouille_domain(), "k.json", &broken).unwrap_err();
    assert!(matches!(err, LoadError::UnsatisfiableGoal { .. }), "{err}");

    // A kind that neither exists nor can be created.
    let broken = GOOD_ENV.replacen(
        "\"goal\": [",
        "\"goal\": [{\"predicate\": \"iscooked\", \"args\": [\"chicken\"], \"ids\": [50]},",
        1,
    );
    let err = Problem::from_env_json(robotouille_domain(), "k.json", &broken).unwrap_err();
    assert!(err.to_string().contains("chicken"), "{err}");
}

#[test]
fn files_that_do_not_exist_are_io_errors() {
    let err = Problem::load_env_file(
        Some(Arc::new(Domain::robotouille())),
        std::path::Path::new("/nonexistent/k.json"),
    )
    .unwrap_err();
    assert!(matches!(err, LoadError::Io { .. }), "{err}");
    let err = Problem::load_instance("synchronous/42_pizza", Some(42)).unwrap_err();
    assert!(matches!(err, LoadError::UnknownInstance { .. }), "{err}");
}

#[test]
fn fuzz_problem_json_an_item_of_a_station_kind_is_refused() {
    // Found by the `problem_json` fuzz target: an item named `table` loaded as an item
    // `table1` beside the station `table1`; its kind predicate `istable` (about stations)
    // was set with an item argument, which wrote another predicate's bit (the state text
    // then said `table2 is a stove` and did not parse back).
    let broken = GOOD_ENV.replacen("\"name\": \"cheese\"", "\"name\": \"table\"", 1);
    let err = Problem::from_env_json(robotouille_domain(), "k.json", &broken).unwrap_err();
    let text = err.to_string();
    assert!(text.contains("`table` is not a kind of item"), "{text}");
    // The same for an extra predicate about another type.
    let broken = GOOD_ENV.replacen(
        "\"name\": \"cheese\",",
        "\"name\": \"cheese\", \"predicates\": [\"istable\"],",
        1,
    );
    let err = Problem::from_env_json(robotouille_domain(), "k.json", &broken).unwrap_err();
    assert!(
        err.to_string()
            .contains("`istable` is not a unary predicate about a item"),
        "{err}"
    );
    // The good file still loads, with its objects' names unique.
    let p = Problem::from_env_json(robotouille_domain(), "k.json", GOOD_ENV).unwrap();
    assert!(p.object_by_name("table1").is_some());
}

#[test]
fn fuzz_domain_json_a_descriptor_that_drops_an_argument_is_refused() {
    // Found by the `domain_json` fuzz target: `item_at`'s descriptor `{1} is at {1}`
    // compiled, and the observation `table1 is at table1` could not be read back.
    let broken = GOOD_DOMAIN.replacen("\"{0} is at {1}\"", "\"{1} is at {1}\"", 1);
    assert_ne!(broken, GOOD_DOMAIN);
    let err = Domain::from_json("d.json", &broken).unwrap_err();
    let text = err.to_string();
    assert!(text.contains("must name every parameter once"), "{text}");
    assert!(text.contains("`{0}` appears 0 times"), "{text}");
    let broken = GOOD_DOMAIN.replacen("\"{0} is a table\"", "\"a table\"", 1);
    assert_ne!(broken, GOOD_DOMAIN);
    assert!(Domain::from_json("d.json", &broken).is_err());
    assert!(Domain::from_json("d.json", GOOD_DOMAIN).is_ok());
}

#[test]
fn fuzz_domain_json_an_action_text_with_surrounding_whitespace_is_refused() {
    // Found by the `domain_json` fuzz target (2026-12-22): the `wait` action's
    // description `" Do nothing"` compiled, and the valid action's text could not be
    // parsed back (answers are trimmed).
    let broken = GOOD_DOMAIN.replacen("\"Do nothing\"", "\" Do nothing\"", 1);
    assert_ne!(broken, GOOD_DOMAIN);
    let text = Domain::from_json("d.json", &broken)
        .unwrap_err()
        .to_string();
    assert!(text.contains("language_description"), "{text}");
    assert!(text.contains("leading or trailing whitespace"), "{text}");
    let broken = GOOD_DOMAIN.replacen("\"{0} is a table\"", "\"{0} is a table \"", 1);
    assert_ne!(broken, GOOD_DOMAIN);
    let text = Domain::from_json("d.json", &broken)
        .unwrap_err()
        .to_string();
    assert!(text.contains("leading or trailing whitespace"), "{text}");
    assert!(Domain::from_json("d.json", GOOD_DOMAIN).is_ok());
}

#[test]
fn fuzz_domain_json_a_descriptor_with_text_glued_to_an_argument_is_refused() {
    // Found by the `domain_json` fuzz target (2026-12-22): `item_at`'s descriptor
    // `{1} has {0}1` compiled, and `table1 has bread11` could not be read back (the `1`
    // became part of the object's name).
    for glued in ["\"{1} has {0}1\"", "\"{1} has x{0}\"", "\"{1}{0}\""] {
        let broken = GOOD_DOMAIN.replacen("\"{1} has {0}\"", glued, 1);
        assert_ne!(broken, GOOD_DOMAIN);
        let text = Domain::from_json("d.json", &broken)
            .unwrap_err()
            .to_string();
        assert!(
            text.contains("must stand as a word of its own"),
            "{glued}: {text}"
        );
    }
    assert!(Domain::from_json("d.json", GOOD_DOMAIN).is_ok());
}

#[test]
fn fuzz_domain_json_a_predicate_position_without_a_descriptor_is_refused() {
    // Found by the `domain_json` fuzz target (2026-12-22): `item_at` with
    // `"language_descriptors": {}` loaded, and the observation then said nowhere which
    // station an item is at, so it did not parse back to the same state.
    let item_at = "\"name\": \"item_at\",\n            \"param_types\": [\"item\", \"station\"],\n            \"language_descriptors\": {\n                \"0\": \"{0} is at {1}\",\n                \"1\": \"{1} has {0}\"\n            }";
    assert!(
        GOOD_DOMAIN.contains(item_at),
        "the domain's item_at changed"
    );
    let head = "\"name\": \"item_at\",\n            \"param_types\": [\"item\", \"station\"],\n            \"language_descriptors\": ";
    for (descriptors, missing) in [
        ("{}", 0),
        ("{ \"1\": \"{1} has {0}\" }", 0),
        ("{ \"0\": \"{0} is at {1}\" }", 1),
    ] {
        let broken = GOOD_DOMAIN.replacen(item_at, &format!("{head}{descriptors}"), 1);
        let text = Domain::from_json("d.json", &broken)
            .unwrap_err()
            .to_string();
        assert!(
            text.contains(&format!(
                "no language descriptor for argument position {missing}"
            )) && text.contains("`item_at`"),
            "{descriptors}: {text}"
        );
    }
    assert!(Domain::from_json("d.json", GOOD_DOMAIN).is_ok());
}
