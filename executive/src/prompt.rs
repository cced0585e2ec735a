//! The Robotouille prompt (in our own words) and the parsing of the model's answer.
//!
//! The user message has these parts, in order: the role and the task goal; the history
//! (the last reasoning and action, when the method keeps history: the policy of
//! Robotouille's best ReAct variant); the feedback about the last rejected answer, if
//! any; the observation block exactly as `pace-sim` renders it, opened by a line
//! `Observation:` (the synthetic server's oracle reads this block); the valid actions;
//! the soft-budget tier text; the answer format `Action: <one valid action>`.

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
}

/// The system message.
pub const SYSTEM: &str = "You control a robot in a kitchen. Each turn you choose exactly one next action from the list of valid actions, so that the robot reaches the goal in as few actions as possible.";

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
    s.push_str(
        "Reply with one line `Action: <action>`, the action copied exactly from the valid actions.",
    );
    s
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
