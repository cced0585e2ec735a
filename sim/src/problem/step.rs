//! The transition function: a step's immediate effects, the special effects it starts or
//! advances (timers, creations), the passive tick, and the turn.

use super::{Action, ActiveEffect, NONE, NodeState, ObjId, Problem, State, StepOutcome};
use crate::domain::{
    BIND_SLOTS, CREATED_SLOT, DELAYED_GOAL_TIME, EffectKind, Lit, MAX_EFFECT_NODES, MAX_PARAMS,
    REPETITIVE_GOAL_REPETITIONS,
};
use crate::error::StepError;

impl Problem {
    #[inline]
    fn apply_lit(&self, state: &mut State, lit: &Lit, bind: &[ObjId], value: bool) {
        if lit.degenerate {
            return;
        }
        if let Some(bit) = self.lit_bit(lit, bind) {
            state.set(bit, value);
        }
    }

    fn binding(action: &Action) -> [ObjId; BIND_SLOTS] {
        let mut b = [NONE; BIND_SLOTS];
        b[..MAX_PARAMS].copy_from_slice(&action.args);
        b
    }

    /// The state after `action`, leaving `state` untouched.
    pub fn predict(&self, state: &State, action: &Action) -> Result<State, StepError> {
        let mut next = state.clone();
        self.step(&mut next, action)?;
        Ok(next)
    }

    /// Performs one environment step in place: immediate effects, then the action's
    /// special effects (active update), then one passive tick of every active effect, then
    /// the goal test. An invalid action leaves the state untouched and is an error.
    /// Does not allocate when the state has room for its effects (see [`State::reserve`]).
    pub fn step(&self, state: &mut State, action: &Action) -> Result<StepOutcome, StepError> {
        if !self.is_valid(state, action) {
            return Err(StepError::InvalidAction {
                action: self.action_text_lossy(action),
            });
        }
        if self.might_run_out_of_slots(state, action) {
            // Rare: do the step on a copy so a failed creation leaves the state untouched.
            let mut copy = state.clone();
            self.apply_valid(&mut copy, action)?;
            *state = copy;
        } else {
            self.apply_valid(state, action)?;
        }
        Ok(StepOutcome {
            done: self.is_goal(state),
        })
    }

    /// Applies an action already known to be valid, without the goal test. Planners use
    /// this on actions they just enumerated.
    pub(crate) fn apply_valid_fast(
        &self,
        state: &mut State,
        action: &Action,
    ) -> Result<(), StepError> {
        if self.might_run_out_of_slots(state, action) {
            let mut copy = state.clone();
            self.apply_valid(&mut copy, action)?;
            *state = copy;
            return Ok(());
        }
        self.apply_valid(state, action)
    }

    fn action_text_lossy(&self, action: &Action) -> String {
        if (action.def as usize) < self.domain.actions.len()
            && action
                .args
                .iter()
                .all(|&a| a == NONE || (a as usize) < self.objects.len())
        {
            self.action_text(action)
        } else {
            format!("<malformed action {action:?}>")
        }
    }

    fn might_run_out_of_slots(&self, state: &State, action: &Action) -> bool {
        if self.domain.creation_bases.is_empty() {
            return false;
        }
        let trees = |action: u8| &self.domain.actions[action as usize].effects;
        let pending = state
            .effects
            .iter()
            .filter(|e| trees(e.action)[e.tree as usize].creates)
            .count()
            + trees(action.def).iter().filter(|t| t.creates).count();
        let free = self
            .creation_slots
            .iter()
            .map(|s| s.len())
            .sum::<usize>()
            .saturating_sub(state.created.len());
        pending > free
    }

    fn apply_valid(&self, state: &mut State, action: &Action) -> Result<(), StepError> {
        let def = &self.domain.actions[action.def as usize];
        let bind = Self::binding(action);
        for lit in &def.immediate {
            self.apply_lit(state, lit, &bind, lit.value);
        }
        for (ti, tree) in def.effects.iter().enumerate() {
            let mut masked = [NONE; BIND_SLOTS];
            for &s in &tree.identity_slots {
                masked[s as usize] = bind[s as usize];
            }
            let fresh = ActiveEffect {
                action: action.def,
                tree: ti as u8,
                bind: masked,
                nodes: [NodeState::default(); MAX_EFFECT_NODES],
            };
            let idx = match state.effects.iter().position(|e| e.same_effect(&fresh)) {
                Some(i) => i,
                None => {
                    state.effects.push(fresh);
                    state.effects.len() - 1
                }
            };
            let mut eff = state.effects[idx];
            self.update(state, &mut eff, 0, true)?;
            state.effects[idx] = eff;
        }
        // Passive tick. Robotouille removes completed effects from the list while
        // iterating over it, so the element after a removed one is skipped this tick.
        let mut i = 0;
        while i < state.effects.len() {
            let mut eff = state.effects[i];
            self.update(state, &mut eff, 0, false)?;
            state.effects[i] = eff;
            if eff.nodes[0].completed {
                state.effects.remove(i);
            }
            i += 1;
        }
        // The turn passes on unless the episode is over (Robotouille checks the goal
        // first); single-player kitchens skip the goal test here.
        let players = self.type_initial.get(2).copied().unwrap_or(0);
        if players > 1 && !self.is_goal(state) {
            state.turn = ((state.turn as u16 + 1) % players) as u8;
        }
        Ok(())
    }

    fn update(
        &self,
        state: &mut State,
        eff: &mut ActiveEffect,
        node: usize,
        active: bool,
    ) -> Result<(), StepError> {
        let tree = &self.domain.actions[eff.action as usize].effects[eff.tree as usize];
        let n = &tree.nodes[node];
        match n.kind {
            EffectKind::Conditional => {
                if !n
                    .conditions
                    .iter()
                    .all(|c| self.lit_holds(state, c, &eff.bind))
                {
                    for l in &n.fx {
                        self.apply_lit(state, l, &eff.bind, !l.value);
                    }
                    return Ok(());
                }
                self.apply_then_children(state, eff, node, active)?;
            }
            // A delayed effect counts passive ticks and fires its nested effects passively;
            // a repetitive one counts activations and fires them actively.
            EffectKind::Delayed => {
                self.count_and_fire(state, eff, node, !active, DELAYED_GOAL_TIME, false)?
            }
            EffectKind::Repetitive => {
                self.count_and_fire(state, eff, node, active, REPETITIVE_GOAL_REPETITIONS, true)?
            }
            EffectKind::Creation { base, .. } => {
                if eff.nodes[node].completed {
                    return Ok(());
                }
                let slots = &self.creation_slots[base as usize];
                let used = state
                    .created
                    .iter()
                    .filter(|&&o| self.objects[o as usize].creation_base == Some(base))
                    .count();
                let Some(&obj) = slots.get(used) else {
                    return Err(StepError::CreationCapacity {
                        base: self.domain.creation_bases[base as usize].0.clone(),
                        capacity: slots.len(),
                    });
                };
                state.created.push(obj);
                eff.bind[CREATED_SLOT] = obj;
                self.apply_then_children(state, eff, node, active)?;
            }
        }
        Ok(())
    }

    /// Applies a node's effects, updates its nested effects in the same mode, and marks it
    /// completed once they all are (conditional and creation effects).
    fn apply_then_children(
        &self,
        state: &mut State,
        eff: &mut ActiveEffect,
        node: usize,
        active: bool,
    ) -> Result<(), StepError> {
        let n = &self.domain.actions[eff.action as usize].effects[eff.tree as usize].nodes[node];
        for l in &n.fx {
            self.apply_lit(state, l, &eff.bind, l.value);
        }
        for &c in &n.children {
            self.update(state, eff, c as usize, active)?;
        }
        eff.nodes[node].completed = n.children.iter().all(|&c| eff.nodes[c as usize].completed);
        Ok(())
    }

    fn count_and_fire(
        &self,
        state: &mut State,
        eff: &mut ActiveEffect,
        node: usize,
        counts: bool,
        goal: u8,
        nested_active: bool,
    ) -> Result<(), StepError> {
        if eff.nodes[node].completed || !counts {
            return Ok(());
        }
        let n = &self.domain.actions[eff.action as usize].effects[eff.tree as usize].nodes[node];
        eff.nodes[node].counter += 1;
        if eff.nodes[node].counter == goal {
            for l in &n.fx {
                self.apply_lit(state, l, &eff.bind, l.value);
            }
            for &c in &n.children {
                self.update(state, eff, c as usize, nested_active)?;
            }
            eff.nodes[node].completed = true;
        }
        Ok(())
    }
}
