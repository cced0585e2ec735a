//! The oracle the synthetic server asks for the right action (closed-loop prompts) or the
//! right plan (open-loop plan requests, see [`PLAN_MARKER`]). The executive implements it
//! with the simulator's planner on the state the prompt describes.

pub use crate::error::OracleError;

/// What the oracle says about a prompt.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OracleReply {
    /// The action a perfect planner would take.
    pub best_action: String,
    /// All valid actions in the described state (wrong answers are drawn from these).
    pub valid_actions: Vec<String>,
}

/// One step of the oracle's plan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlanStep {
    /// The action a perfect planner takes at this point of its plan.
    pub action: String,
    /// The valid actions of the state the plan predicts at this point (the state the
    /// action is taken in): a wrong plan line that is still a valid action at that point
    /// is drawn from these.
    pub valid_actions: Vec<String>,
}

/// Tells the right action for a prompt (the user part, before the thinking block).
pub trait Oracle: Send + Sync {
    /// Reads the observation in `prompt` and returns the best and the valid actions.
    fn consult(&self, prompt: &str) -> Result<OracleReply, OracleError>;

    /// The whole plan from the state `prompt` describes to the goal, each step with the
    /// valid actions of the state the plan predicts there (empty at the goal). The
    /// default, for oracles that cannot plan ahead, is the one step [`Oracle::consult`]
    /// gives.
    fn plan(&self, prompt: &str) -> Result<Vec<PlanStep>, OracleError> {
        let r = self.consult(prompt)?;
        Ok(vec![PlanStep {
            action: r.best_action,
            valid_actions: r.valid_actions,
        }])
    }
}

/// The marker of an open-loop plan request: a user part that contains it (the executive's
/// plan instruction says "... a line `Plan:` ...", with the backticks) asks for the whole
/// plan, one action per line after a line `Plan:`, instead of one `Action:` line.
pub const PLAN_MARKER: &str = "`Plan:`";

/// The line that opens the plan in an answer (and the answer prefix of a plan request).
pub const PLAN_PREFIX: &str = "Plan:";

/// The line that opens a visible thought before the action (ReAct's `Thought:`; the
/// answer prefix of a request that reasons aloud instead of in a thinking block).
pub const THOUGHT_PREFIX: &str = "Thought:";

/// Whether the user part of a prompt asks for a whole plan (it contains [`PLAN_MARKER`]).
pub fn is_plan_request(user: &str) -> bool {
    user.contains(PLAN_MARKER)
}

/// The valid actions listed in a Robotouille-style prompt: the lines after a line
/// `Valid Actions:`, up to the first blank line (surrounding whitespace and a leading
/// `- ` or `N. ` enumeration are stripped). Empty if there is no such block.
pub fn valid_actions_block(prompt: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut inside = false;
    for line in prompt.lines() {
        let t = line.trim();
        if !inside {
            if t.eq_ignore_ascii_case("Valid Actions:") {
                inside = true;
            }
            continue;
        }
        if t.is_empty() {
            break;
        }
        let t = t.strip_prefix("- ").unwrap_or(t);
        let t = match t.split_once(". ") {
            Some((n, rest)) if !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()) => rest,
            _ => t,
        };
        out.push(t.trim().to_string());
    }
    out
}

/// Extracts the action from an answer: the text after the last `Action:` (up to the end
/// of that line), trimmed. `None` if there is no `Action:`.
pub fn parse_action(answer: &str) -> Option<&str> {
    let i = answer.rfind("Action:")?;
    let rest = &answer[i + "Action:".len()..];
    let line = rest.lines().next().unwrap_or("");
    let a = line.trim().trim_matches('`').trim();
    (!a.is_empty()).then_some(a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_valid_actions_block() {
        let p =
            "State: x\nValid Actions:\n- move(a, b)\n2. pick(a, c)\nstack(a, d)  \n\nAction: ?\n";
        assert_eq!(
            valid_actions_block(p),
            vec!["move(a, b)", "pick(a, c)", "stack(a, d)"]
        );
        assert!(valid_actions_block("nothing").is_empty());
        assert_eq!(
            parse_action("blah\nAction: pick(a, c)\n"),
            Some("pick(a, c)")
        );
        assert_eq!(parse_action("Action:  `move(x)` "), Some("move(x)"));
        assert_eq!(parse_action("no"), None);
        assert!(is_plan_request("x\nReply with a line `Plan:`, then ..."));
        assert!(!is_plan_request("Reply with one line `Action: <action>`."));
    }
}
