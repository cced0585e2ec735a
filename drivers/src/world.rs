//! The simulated actuator's world: `pace-sim` (the Robotouille world model).
//!
//! [`SimWorld`] implements [`World`] for a [`pace_sim::Problem`]. Commands are resolved by
//! enumerating the valid actions of the current state (no allocation) and matching the
//! command's [`ActionId`] (see [`action_id`]) and its text; an action that is not valid in
//! the current state therefore never starts.

use core::fmt;
use std::sync::Arc;

use iceoryx2_bb_container::string::String as _;
use pace_sim::{Action, Problem, State};

use crate::api::{
    ActionCategory, ActionCommand, ActionId, ActionText, InstanceRef, ResetError, Step,
    WorldFingerprint,
};
use crate::sim::{World, WorldApplyError};
use crate::time::Nanos;
use crate::timeline::TimeModel;

/// Room reserved in a state's effect and created-object lists so that stepping it in place
/// never allocates.
pub const STATE_RESERVE: usize = 256;

/// The contract's category for a `pace-sim` category.
pub fn category_of(c: pace_sim::ActionCategory) -> ActionCategory {
    match c {
        pace_sim::ActionCategory::Move => ActionCategory::Move,
        pace_sim::ActionCategory::Manipulate => ActionCategory::Manipulate,
        pace_sim::ActionCategory::Process => ActionCategory::Process,
        pace_sim::ActionCategory::Fill => ActionCategory::Fill,
        pace_sim::ActionCategory::Noop => ActionCategory::Noop,
    }
}

/// A stable 64-bit id of a grounded action (FNV-1a over its definition index and object
/// ids; never zero). Equal actions of one problem always get equal ids.
pub fn action_id(problem: &Problem, action: &Action) -> ActionId {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |v: u64| {
        for b in v.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    eat(action.definition_index() as u64);
    for &o in problem.action_objects(action) {
        eat(u64::from(o));
    }
    ActionId(h.max(1))
}

pub use crate::api::FixedWriter;

/// Compares written text with `target` (ASCII case-insensitive) without buffering it.
struct TextMatcher<'a> {
    target: &'a [u8],
    pos: usize,
    ok: bool,
}

impl fmt::Write for TextMatcher<'_> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        for b in s.bytes() {
            match self.target.get(self.pos) {
                Some(t) if t.eq_ignore_ascii_case(&b) => self.pos += 1,
                _ => {
                    self.ok = false;
                    return Err(fmt::Error);
                }
            }
        }
        Ok(())
    }
}

fn text_matches(problem: &Problem, action: &Action, text: &[u8]) -> bool {
    let mut m = TextMatcher {
        target: text,
        pos: 0,
        ok: true,
    };
    // `write_action_text` ignores the writer's result; the matcher records a mismatch.
    problem.write_action_text(action, &mut m);
    m.ok && m.pos == text.len()
}

/// The action's text in a fixed-capacity string (no allocation).
pub fn action_text(problem: &Problem, action: &Action) -> ActionText {
    let mut t = ActionText::new();
    problem.write_action_text(action, &mut FixedWriter(&mut t));
    t
}

/// The command for executing `action` as `step`, with the duration the time model gives it.
pub fn command_for(
    problem: &Problem,
    step: Step,
    action: &Action,
    model: &TimeModel,
) -> ActionCommand {
    let category = category_of(problem.category(action));
    ActionCommand {
        step,
        action: action_id(problem, action),
        text: action_text(problem, action),
        category,
        nominal: model.duration(category),
        deadline: None,
    }
}

/// `pace-sim` as the simulated actuator's world.
#[derive(Debug, Clone)]
pub struct SimWorld {
    problem: Arc<Problem>,
}

impl SimWorld {
    /// A world over `problem`.
    pub fn new(problem: Arc<Problem>) -> Self {
        SimWorld { problem }
    }

    /// Loads a Robotouille instance (`"synchronous/0_cheese_sandwich"`, seed 42, ...).
    pub fn load(task: &str, seed: Option<u64>) -> Result<Self, pace_sim::LoadError> {
        Ok(SimWorld::new(Arc::new(Problem::load_instance(task, seed)?)))
    }

    /// The problem.
    pub fn problem(&self) -> &Arc<Problem> {
        &self.problem
    }

    /// The initial state, with room reserved so that stepping it never allocates.
    pub fn initial_state(&self) -> State {
        let mut s = self.problem.initial_state();
        Self::prepare(&mut s);
        s
    }

    /// Reserves room in `state` so that stepping it in place never allocates.
    pub fn prepare(state: &mut State) {
        state.reserve(STATE_RESERVE, STATE_RESERVE);
    }
}

impl World for SimWorld {
    type State = State;
    type Action = Action;

    /// The valid action whose id equals the command's (unless the id is 0) and whose text
    /// equals the command's (unless the text is empty; case-insensitive).
    fn resolve(&self, state: &State, cmd: &ActionCommand) -> Option<Action> {
        if cmd.action.0 == 0 && cmd.text.is_empty() {
            return None;
        }
        let p = &*self.problem;
        let mut found = None;
        p.for_each_valid_action(state, |a| {
            if found.is_none()
                && (cmd.action.0 == 0 || action_id(p, &a) == cmd.action)
                && (cmd.text.is_empty() || text_matches(p, &a, cmd.text.as_bytes()))
            {
                found = Some(a);
            }
        });
        found
    }

    fn category(&self, action: &Action) -> ActionCategory {
        category_of(self.problem.category(action))
    }

    fn apply(&self, state: &mut State, action: &Action) -> Result<(), WorldApplyError> {
        self.problem
            .step(state, action)
            .map(|_| ())
            .map_err(|_| WorldApplyError)
    }

    fn fingerprint(&self, state: &State) -> WorldFingerprint {
        WorldFingerprint(state.fingerprint())
    }

    /// Loads the embedded instance (the problem of the current one when it is that
    /// instance already, so a reset between two episodes of one goal does not reload).
    fn reset_to(&mut self, instance: InstanceRef<'_>) -> Result<State, ResetError> {
        let p = &self.problem;
        let same = p.task() == Some(instance.task.trim_start_matches("base/"))
            && p.seed() == instance.seed;
        if !same {
            *self = SimWorld::load(instance.task, instance.seed)
                .map_err(|_| ResetError::UnknownInstance)?;
        }
        Ok(self.initial_state())
    }
}

/// Nominal duration of `action` under `model` (unscaled seconds, for reports).
pub fn nominal_of(problem: &Problem, action: &Action, model: &TimeModel) -> Nanos {
    model.nominal(category_of(problem.category(action)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::{Actuator, ActuatorStatus, Outcome, SubmitError};
    use crate::sim::SimActuator;
    use crate::time::MockClock;
    use crate::timeline::{FaultPlan, TimelineConfig};

    fn world() -> SimWorld {
        SimWorld::load("synchronous/0_cheese_sandwich", Some(42)).unwrap()
    }

    #[test]
    fn every_valid_action_resolves_to_itself() {
        let w = world();
        let p = w.problem().clone();
        let s = w.initial_state();
        let actions = p.valid_actions(&s);
        assert!(!actions.is_empty());
        for a in &actions {
            let cmd = command_for(&p, 0, a, &TimeModel::default());
            assert_eq!(cmd.text.as_bytes(), p.action_text(a).as_bytes());
            assert_eq!(w.resolve(&s, &cmd), Some(*a));
            // Text alone, id alone.
            let mut by_text = cmd;
            by_text.action = ActionId(0);
            assert_eq!(w.resolve(&s, &by_text), Some(*a));
            let mut by_id = cmd;
            by_id.text = ActionText::new();
            assert_eq!(w.resolve(&s, &by_id), Some(*a));
            // A wrong text with the right id does not resolve.
            let mut wrong = cmd;
            wrong.text = crate::api::fixed_text("Move robot1 from nowhere to nowhere");
            assert_eq!(w.resolve(&s, &wrong), None);
        }
        let ids: std::collections::HashSet<_> = actions.iter().map(|a| action_id(&p, a)).collect();
        assert_eq!(ids.len(), actions.len());
    }

    #[test]
    fn category_comes_from_the_sim_action() {
        let w = world();
        let p = w.problem().clone();
        let s = w.initial_state();
        let first = p.valid_actions(&s)[0];
        assert_eq!(p.action_text(&first), "Move robot1 from table1 to board1");
        assert_eq!(w.category(&first), ActionCategory::Move);
        let cmd = command_for(&p, 0, &first, &TimeModel::scaled(0.5));
        assert_eq!(cmd.nominal, Nanos::from_millis(1500));
    }

    #[test]
    fn simulated_actuator_applies_the_plan_of_an_instance_to_the_goal() {
        let w = world();
        let p = w.problem().clone();
        let plan = pace_sim::plan::astar(&p, &p.initial_state(), &Default::default()).unwrap();
        let (clock, h) = MockClock::mock();
        let model = TimeModel::scaled(0.001);
        let mut a = SimActuator::new(
            w.clone(),
            w.initial_state(),
            clock,
            TimelineConfig {
                model,
                ..TimelineConfig::default()
            },
        );
        let mut expected = p.initial_state();
        for (i, act) in plan.actions.iter().enumerate() {
            let cmd = command_for(&p, i as Step, act, &model);
            let acc = a.submit(&cmd).unwrap();
            assert_eq!(acc.expected_end - acc.start, model.duration(cmd.category));
            h.advance(acc.expected_end - acc.start);
            let st = a.poll().unwrap();
            p.step(&mut expected, act).unwrap();
            match st {
                ActuatorStatus::Done { outcome, world, .. } => {
                    assert_eq!(outcome, Outcome::Succeeded);
                    assert_eq!(world, WorldFingerprint(expected.fingerprint()));
                }
                other => panic!("{other:?}"),
            }
        }
        assert!(p.is_goal(a.world_state()));
    }

    #[test]
    fn an_action_invalid_in_the_current_state_is_rejected_and_failures_keep_the_world() {
        let w = world();
        let p = w.problem().clone();
        let s0 = w.initial_state();
        let first = p.valid_actions(&s0)[0];
        let (clock, h) = MockClock::mock();
        let mut a = SimActuator::new(
            w.clone(),
            w.initial_state(),
            clock,
            TimelineConfig {
                model: TimeModel::scaled(0.001),
                faults: FaultPlan::fail_steps(&[0]).unwrap(),
                ..TimelineConfig::default()
            },
        );
        let cmd = command_for(&p, 0, &first, &TimeModel::scaled(0.001));
        a.submit(&cmd).unwrap();
        h.advance(Nanos::from_millis(10));
        assert!(matches!(
            a.poll().unwrap(),
            ActuatorStatus::Done {
                outcome: Outcome::Failed { .. },
                ..
            }
        ));
        assert_eq!(a.world_state(), &s0);
        // Now succeed with it; afterwards the same move (robot no longer at table1) is invalid.
        let cmd1 = command_for(&p, 1, &first, &TimeModel::scaled(0.001));
        a.submit(&cmd1).unwrap();
        h.advance(Nanos::from_millis(10));
        a.poll().unwrap();
        assert_ne!(a.world_state(), &s0);
        let again = command_for(&p, 2, &first, &TimeModel::scaled(0.001));
        assert_eq!(a.submit(&again), Err(SubmitError::InvalidAction));
    }

    #[test]
    fn a_reset_restores_the_initial_world_or_loads_another_instance() {
        use crate::api::{InstanceRef, ResetError};
        let w = world();
        let p = w.problem().clone();
        let s0 = WorldFingerprint(w.initial_state().fingerprint());
        let (clock, h) = MockClock::mock();
        let model = TimeModel::scaled(0.001);
        let mut a = SimActuator::new(
            w.clone(),
            w.initial_state(),
            clock,
            TimelineConfig {
                model,
                ..TimelineConfig::default()
            },
        );
        let first = p.valid_actions(&p.initial_state())[0];
        let acc = a.submit(&command_for(&p, 0, &first, &model)).unwrap();
        let here = InstanceRef {
            task: "synchronous/0_cheese_sandwich",
            seed: Some(42),
        };
        // Not while an action runs.
        assert_eq!(a.reset(here), Err(ResetError::Busy { running: 0 }));
        h.advance(acc.expected_end - acc.start);
        a.poll().unwrap();
        assert_ne!(a.world_fingerprint(), Some(s0));
        a.reset(here).unwrap();
        assert_eq!(a.world_fingerprint(), Some(s0));
        assert_eq!(a.status(), ActuatorStatus::Idle);
        // The same first action is valid again.
        a.submit(&command_for(&p, 1, &first, &model)).unwrap();
        h.advance(Nanos::from_secs(10));
        a.poll().unwrap();
        // Another instance: its initial world.
        let other = SimWorld::load("synchronous/1_lettuce_sandwich", Some(126)).unwrap();
        a.reset(InstanceRef {
            task: "synchronous/1_lettuce_sandwich",
            seed: Some(126),
        })
        .unwrap();
        assert_eq!(
            a.world_fingerprint(),
            Some(WorldFingerprint(other.initial_state().fingerprint()))
        );
        assert_eq!(
            a.reset(InstanceRef {
                task: "synchronous/no_such_task",
                seed: Some(1),
            }),
            Err(ResetError::UnknownInstance)
        );
    }
}
