//! Step records in exactly the format of Robotouille's golden traces, so a replay can be
//! diffed against them after canonical JSON formatting.

use serde::Serialize;
use serde_json::{Map, Value, json};

use crate::domain::EffectKind;
use crate::problem::{ActiveEffect, Problem, State};

/// One record of a trace: the initial state (no `action`) or the state after a step.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TraceRecord {
    pub t: u32,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub action: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub action_index: Option<usize>,
    pub observation: String,
    pub valid_actions: Vec<String>,
    pub true_predicates: Vec<String>,
    pub special_effects: Vec<Value>,
    pub done: bool,
}

impl Problem {
    /// The record describing `state` at time `t`, after `action` (chosen at
    /// `action_index` of the previous record's valid actions), or the initial record.
    pub fn trace_record(
        &self,
        state: &State,
        t: u32,
        action: Option<(String, usize)>,
    ) -> TraceRecord {
        let (action, action_index) = match action {
            Some((a, i)) => (Some(a), Some(i)),
            None => (None, None),
        };
        TraceRecord {
            t,
            action,
            action_index,
            observation: self.observation_text(state),
            valid_actions: self.valid_action_texts(state),
            true_predicates: self.true_predicates(state),
            special_effects: state
                .effects
                .iter()
                .map(|e| self.effect_json(e, 0))
                .collect(),
            done: self.is_goal(state),
        }
    }

    fn effect_json(&self, eff: &ActiveEffect, node: usize) -> Value {
        let tree = &self.domain.actions[eff.action as usize].effects[eff.tree as usize];
        let n = &tree.nodes[node];
        let lits = |lits: &[crate::domain::Lit]| -> Value {
            Value::Array(
                lits.iter()
                    .map(|l| {
                        let mut s = String::new();
                        self.lit_text(l, &eff.bind, &mut s);
                        json!([s, l.value])
                    })
                    .collect(),
            )
        };
        let mut m = Map::new();
        let ty = match n.kind {
            EffectKind::Conditional => "ConditionalEffect",
            EffectKind::Delayed => "DelayedEffect",
            EffectKind::Repetitive => "RepetitiveEffect",
            EffectKind::Creation { .. } => "CreationEffect",
        };
        m.insert("type".into(), json!(ty));
        let arg = eff.bind[n.param_slot as usize];
        let arg = if arg == crate::problem::NONE {
            Value::Null
        } else {
            json!(self.object_name(arg))
        };
        m.insert("arg".into(), arg);
        m.insert("completed".into(), json!(eff.nodes[node].completed));
        match n.kind {
            EffectKind::Conditional => {
                m.insert("conditions".into(), lits(&n.conditions));
            }
            EffectKind::Delayed => {
                m.insert("current_time".into(), json!(eff.nodes[node].counter));
                m.insert("goal_time".into(), json!(crate::domain::DELAYED_GOAL_TIME));
            }
            EffectKind::Repetitive => {
                m.insert("current_repetitions".into(), json!(eff.nodes[node].counter));
                m.insert(
                    "goal_repetitions".into(),
                    json!(crate::domain::REPETITIVE_GOAL_REPETITIONS),
                );
            }
            EffectKind::Creation { .. } => {}
        }
        m.insert("effects".into(), lits(&n.fx));
        if !n.children.is_empty() {
            m.insert(
                "nested".into(),
                Value::Array(
                    n.children
                        .iter()
                        .map(|&c| self.effect_json(eff, c as usize))
                        .collect(),
                ),
            );
        }
        Value::Object(m)
    }
}
