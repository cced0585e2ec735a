//! The Robotouille prompt (in our own words) and the parsing of the model's answer.
//!
//! The user message has these parts, in order: the role and the task goal; the history
//! (the last reasoning and action, when the method keeps history: the policy of
//! Robotouille's best ReAct variant); the feedback about the last rejected answer, if
//! any; the observation block exactly as `pace-sim` renders it, opened by a line
//! `Observation:` (the synthetic server's oracle reads this block); the valid actions;
//! the soft-budget tier text; the answer format `Action: <one valid action>`.
//!
//! Open-loop methods ask once for the whole plan instead ([`PromptParts::plan`]): the same
//! parts, with [`PLAN_INSTRUCTION`] as the answer format (its `` `Plan:` `` is the
//! synthetic model's [`pace_llm_bridge::oracle::PLAN_MARKER`]), and [`parse_plan`] reads
//! the answer into action texts, which are checked only when each is executed.

use pace_sim::{Action, Problem, State};

/// The last step, shown to the model when the method keeps history.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct History {
    /// The reasoning that led to the last action (truncated to `MAX_HISTORY_CHARS`).
    pub reasoning: String,
    /// The last action taken.
    pub action: String,
}

/// Longest history reasoning kept in the prompt, in bytes.
pub const MAX_HISTORY_CHARS: usize = 1200;

/// Everything one prompt says.
#[derive(Debug, Clone)]
pub struct PromptParts<'a> {
    /// The task's goal description.
    pub goal: &'a str,
    /// The object blocks (`Problem::state_text`) of the current or predicted state.
    pub observation: &'a str,
    /// The valid actions in that state.
    pub valid_actions: &'a [String],
    /// The last reasoning and action, if the method keeps history.
    pub history: Option<&'a History>,
    /// Feedback about the last rejected answer.
    pub feedback: Option<&'a str>,
    /// The soft-budget tier text, if the method states the budget.
    pub budget_text: Option<&'a str>,
    /// Ask for the complete plan to the goal ([`PLAN_INSTRUCTION`]) instead of one action.
    pub plan: bool,
    /// Ask for a visible thought (`Thought:`) before the action (ReAct's format).
    pub thought: bool,
}

/// The system message.
pub const SYSTEM: &str = "You control a robot in a kitchen. Each turn you choose exactly one next action from the list of valid actions, so that the robot reaches the goal in as few actions as possible.";

/// The system message of a plan request (open-loop methods).
pub const SYSTEM_PLAN: &str = "You control a robot in a kitchen. You write the complete plan of actions that takes the robot from the current state to the goal in as few actions as possible, each action chosen from the actions that are valid in the state the actions before it lead to.";

/// The answer format of a plan request. It contains the plan marker `` `Plan:` `` the
/// synthetic model recognises plan requests by.
pub const PLAN_INSTRUCTION: &str = "Reply with the complete plan from this observation to the goal: a line `Plan:`, then one action per line, in the order the robot is to take them, each written exactly in the syntax of the valid actions. The valid actions above are those of the current state; each later action must be valid in the state the actions before it lead to.";

/// Builds the user message.
pub fn user_message(p: &PromptParts<'_>) -> String {
    let mut s = String::with_capacity(p.observation.len() + 1024);
    s.push_str("Goal: ");
    s.push_str(p.goal);
    s.push_str("\n\n");
    if let Some(h) = p.history {
        s.push_str("Your previous step:\nReasoning: ");
        let r = h.reasoning.trim();
        let mut end = r.len().min(MAX_HISTORY_CHARS);
        while !r.is_char_boundary(end) {
            end -= 1;
        }
        s.push_str(&r[..end]);
        if end < r.len() {
            s.push_str(" ...");
        }
        s.push_str("\nAction taken: ");
        s.push_str(&h.action);
        s.push_str("\n\n");
    }
    if let Some(f) = p.feedback {
        s.push_str("Your last answer was rejected: ");
        s.push_str(f);
        s.push_str("\n\n");
    }
    s.push_str(crate::oracle::OBSERVATION_MARKER);
    s.push('\n');
    s.push_str(p.observation);
    s.push_str("\n\nValid Actions:\n");
    for a in p.valid_actions {
        s.push_str(a);
        s.push('\n');
    }
    s.push('\n');
    if let Some(b) = p.budget_text {
        s.push_str(b);
        s.push('\n');
    }
    if p.plan {
        s.push_str(PLAN_INSTRUCTION);
    } else if p.thought {
        s.push_str(THOUGHT_INSTRUCTION);
    } else {
        s.push_str(
            "Reply with one line `Action: <action>`, the action copied exactly from the valid actions.",
        );
    }
    s
}

/// The answer format of a method that reasons aloud (ReAct).
pub const THOUGHT_INSTRUCTION: &str = "Reply with a line `Thought: <your reasoning about the next action>`, then one line `Action: <action>`, the action copied exactly from the valid actions.";

/// The visible thought of an answer: the text after its first `Thought:` (or from its
/// start) up to its last `Action:`, trimmed; empty when there is none.
pub fn visible_thought(answer: &str) -> &str {
    let end = answer.rfind("Action:").unwrap_or(answer.len());
    let head = &answer[..end];
    let start = head
        .find(pace_llm_bridge::oracle::THOUGHT_PREFIX)
        .map_or(0, |i| i + pace_llm_bridge::oracle::THOUGHT_PREFIX.len());
    head[start..].trim()
}

/// Why an answer was not accepted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AnswerError {
    /// No `Action:` line.
    #[error(
        "the answer has no line `Action: <action>`. Reply with one valid action in that format."
    )]
    NoAction,
    /// The action is not among the valid actions.
    #[error("{0}")]
    Invalid(String),
}

/// Parses the model's answer against the valid actions of `state`: the text after the
/// last `Action:`, matched exactly, then ignoring case, whitespace and punctuation.
pub fn parse_answer(problem: &Problem, state: &State, answer: &str) -> Result<Action, AnswerError> {
    let text = pace_llm_bridge::oracle::parse_action(answer).ok_or(AnswerError::NoAction)?;
    problem
        .parse_action_tolerant(state, text)
        .map_err(|e| AnswerError::Invalid(e.feedback()))
}

/// Why a plan answer gave no plan.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlanError {
    /// No line of the answer is an action.
    #[error(
        "the answer has no plan: after a line `Plan:`, write one valid action per line, in order."
    )]
    NoActions,
}

/// Parses a plan answer into its action texts, in order: the lines after the last
/// `Plan:` (the whole answer if there is none; text after `Plan:` on its own line counts
/// as a line). Each line is trimmed and loses an enumeration (`1.`, `2)`, `3:`, `Step 4:`),
/// a bullet (`-`, `*`, `+`), an `Action:` prefix, surrounding backticks or quotes and a
/// trailing `.`, `,` or `;`. Blank lines are skipped, and so is commentary: a line that
/// names no object of the problem and is no action of the domain (e.g. `Here is the
/// plan`). Every other line is an action text, valid or not: validity is checked only
/// when the action is due, against the actual state. No action line is an error.
pub fn parse_plan(
    problem: &Problem,
    state: &State,
    answer: &str,
) -> Result<Vec<String>, PlanError> {
    let prefix = pace_llm_bridge::oracle::PLAN_PREFIX;
    let body = match answer.rfind(prefix) {
        Some(i) => &answer[i + prefix.len()..],
        None => answer,
    };
    let actions: Vec<String> = body
        .lines()
        .filter_map(plan_line)
        .filter(|t| is_action_like(problem, state, t))
        .map(str::to_string)
        .collect();
    if actions.is_empty() {
        return Err(PlanError::NoActions);
    }
    Ok(actions)
}

/// A plan line without its enumeration, bullet, `Action:` prefix and quotes (`None` if
/// nothing is left).
fn plan_line(line: &str) -> Option<&str> {
    let mut t = line.trim();
    if let Some(rest) = t.strip_prefix(['-', '*', '+', '\u{2022}']) {
        t = rest.trim_start();
    }
    // `Step 3:` / `step 3.`
    if t.len() > 4 && t.is_char_boundary(4) && t[..4].eq_ignore_ascii_case("step") {
        let rest = t[4..].trim_start();
        let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
        if digits > 0 && rest[digits..].starts_with([':', '.', ')']) {
            t = rest[digits + 1..].trim_start();
        }
    }
    // `1.` / `2)` / `3:`
    let digits = t.bytes().take_while(u8::is_ascii_digit).count();
    if digits > 0 && t[digits..].starts_with(['.', ')', ':']) {
        t = t[digits + 1..].trim_start();
    }
    if let Some(rest) = t.strip_prefix("Action:") {
        t = rest.trim_start();
    }
    let t = t
        .trim_matches(|c: char| c == '`' || c == '"' || c == '\'' || c.is_whitespace())
        .trim_end_matches(['.', ',', ';'])
        .trim();
    (!t.is_empty()).then_some(t)
}

/// Whether `text` reads as an action (valid now or not): it names an object of the
/// problem, or it is one of the domain's actions.
fn is_action_like(problem: &Problem, state: &State, text: &str) -> bool {
    text.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .any(|w| !w.is_empty() && problem.object_by_name(&w.to_ascii_lowercase()).is_some())
        || problem.parse_action_tolerant(state, text).is_ok()
        || problem.parse_action_any(state, text).is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prompt_round_trips_through_the_oracle_and_answers_parse() {
        let p = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
        let s = p.initial_state();
        let obs = p.state_text(&s);
        let valid = p.valid_action_texts(&s);
        let h = History {
            reasoning: "x".repeat(2000),
            action: valid[0].clone(),
        };
        let msg = user_message(&PromptParts {
            goal: p.goal_description(),
            observation: &obs,
            valid_actions: &valid,
            history: Some(&h),
            feedback: Some("The action 'fly' is not valid. Please provide a valid action."),
            budget_text: Some("Thinking budget: about 50 tokens."),
            plan: false,
            thought: false,
        });
        assert!(msg.contains(" ...\nAction taken: "));
        assert!(msg.contains("rejected: The action 'fly'"));
        let back = p
            .parse_observation(crate::oracle::observation_block(&msg))
            .unwrap();
        assert!(back.same_observable(&s));
        let oracle = crate::oracle::RobotouilleOracle::new(p.clone());
        use pace_llm_bridge::Oracle;
        assert_eq!(oracle.consult(&msg).unwrap().valid_actions, valid);

        let a = parse_answer(&p, &s, &format!("Action: {}", valid[1])).unwrap();
        assert_eq!(p.action_text(&a), valid[1]);
        let sloppy = format!("I think.\nAction: `{}.`", valid[1].to_uppercase());
        assert_eq!(parse_answer(&p, &s, &sloppy).unwrap(), a);
        assert_eq!(parse_answer(&p, &s, "no idea"), Err(AnswerError::NoAction));
        let e = parse_answer(&p, &s, "Action: fly away").unwrap_err();
        assert!(e.to_string().contains("not valid"), "{e}");
    }
}

#[cfg(test)]
mod thought_tests {
    use super::*;

    #[test]
    fn the_visible_thought_is_the_text_between_thought_and_the_last_action() {
        assert_eq!(
            visible_thought("Thought: first the bread.\nAction: move(a, b)\n"),
            "first the bread."
        );
        // No `Thought:` line: everything before the action.
        assert_eq!(visible_thought("I will move.\nAction: x"), "I will move.");
        assert_eq!(visible_thought("Action: x"), "");
        // No action: the whole thought (an answer cut inside it).
        assert_eq!(visible_thought("Thought: hmm, the"), "hmm, the");
        // The last action line counts; an earlier one is part of the thought.
        assert_eq!(
            visible_thought("Thought: not Action: y here\nAction: x"),
            "not Action: y here"
        );
    }

    #[test]
    fn a_thought_prompt_asks_for_the_thought_then_the_action() {
        let p = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
        let s = p.initial_state();
        let obs = p.state_text(&s);
        let valid = p.valid_action_texts(&s);
        let msg = user_message(&PromptParts {
            goal: p.goal_description(),
            observation: &obs,
            valid_actions: &valid,
            history: None,
            feedback: None,
            budget_text: None,
            plan: false,
            thought: true,
        });
        assert!(msg.ends_with(THOUGHT_INSTRUCTION));
        assert!(THOUGHT_INSTRUCTION.contains("`Thought:"));
        assert!(THOUGHT_INSTRUCTION.contains("`Action: <action>`"));
    }
}

#[cfg(test)]
mod plan_tests {
    use super::*;

    fn problem() -> (Problem, State) {
        let p = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
        let s = p.initial_state();
        (p, s)
    }

    #[test]
    fn a_plan_prompt_asks_for_the_whole_plan_and_keeps_what_the_oracle_reads() {
        let (p, s) = problem();
        let obs = p.state_text(&s);
        let valid = p.valid_action_texts(&s);
        let msg = user_message(&PromptParts {
            goal: p.goal_description(),
            observation: &obs,
            valid_actions: &valid,
            history: None,
            feedback: None,
            budget_text: None,
            plan: true,
            thought: false,
        });
        assert!(msg.ends_with(PLAN_INSTRUCTION));
        assert!(!msg.contains("`Action: <action>`"));
        assert!(pace_llm_bridge::oracle::is_plan_request(&msg));
        assert!(PLAN_INSTRUCTION.contains(pace_llm_bridge::oracle::PLAN_MARKER));
        // The observation and the valid actions are there for the oracle.
        let back = p
            .parse_observation(crate::oracle::observation_block(&msg))
            .unwrap();
        assert!(back.same_observable(&s));
        assert_eq!(pace_llm_bridge::oracle::valid_actions_block(&msg), valid);
        // A closed-loop prompt is no plan request.
        let one = user_message(&PromptParts {
            goal: p.goal_description(),
            observation: &obs,
            valid_actions: &valid,
            history: None,
            feedback: None,
            budget_text: None,
            plan: false,
            thought: false,
        });
        assert!(!pace_llm_bridge::oracle::is_plan_request(&one));
    }

    #[test]
    fn a_plan_answer_is_read_line_by_line() {
        let (p, s) = problem();
        let v = p.valid_action_texts(&s);
        let plain = format!("Plan:\n{}\n{}\n", v[0], v[1]);
        assert_eq!(
            parse_plan(&p, &s, &plain).unwrap(),
            vec![v[0].clone(), v[1].clone()]
        );
        // Numbering, bullets, blank lines, quotes and an `Action:` prefix are tolerated.
        let sloppy = format!(
            "Sure.\nPlan:\n\n1. {}\n2) `{}`\n\n- Action: {}.\n  * Step 4: {}\n",
            v[0], v[1], v[2], v[0]
        );
        assert_eq!(
            parse_plan(&p, &s, &sloppy).unwrap(),
            vec![v[0].clone(), v[1].clone(), v[2].clone(), v[0].clone()]
        );
        // Commentary lines are skipped; action lines are kept whether or not they are
        // valid now (later actions are valid only later; an invalid one ends the episode
        // when it is due).
        let later = "Stack bread2 on table1 using robot1";
        let with_prose = format!(
            "Plan:\nHere is my plan.\n{}\njuggle(robot1, nothing3)\n{later}\nThis reaches the goal.\n",
            v[0]
        );
        assert_eq!(
            parse_plan(&p, &s, &with_prose).unwrap(),
            vec![
                v[0].clone(),
                "juggle(robot1, nothing3)".into(),
                later.into()
            ]
        );
        // The text after the last `Plan:` is the plan; one on the same line counts.
        let inline = format!("Plan: {}\n", v[1]);
        assert_eq!(parse_plan(&p, &s, &inline).unwrap(), vec![v[1].clone()]);
        let twice = format!("Plan:\n{}\nPlan:\n{}\n", v[0], v[1]);
        assert_eq!(parse_plan(&p, &s, &twice).unwrap(), vec![v[1].clone()]);
        // Without `Plan:` every line is read.
        assert_eq!(parse_plan(&p, &s, &v[2]).unwrap(), vec![v[2].clone()]);
        // `Do nothing` names no object but is an action.
        assert!(v.iter().any(|a| a == "Do nothing"));
        assert_eq!(
            parse_plan(&p, &s, "Plan:\nDo nothing").unwrap(),
            vec!["Do nothing"]
        );
    }

    #[test]
    fn a_plan_without_an_action_line_is_an_error_with_feedback() {
        let (p, s) = problem();
        for answer in [
            "",
            "Plan:\n",
            "Plan:\n\n\n",
            "Plan:\nI am not sure.\n- \n3.\n",
            "no idea",
        ] {
            let e = parse_plan(&p, &s, answer).unwrap_err();
            assert_eq!(e, PlanError::NoActions, "{answer:?}");
            assert!(e.to_string().contains("`Plan:`"), "{e}");
        }
    }
}
