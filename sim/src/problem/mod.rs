//! A loaded problem (domain + environment): its objects, the layout of its ground
//! predicates' bits, its initial state and goal, and the queries over a state. The
//! operations on it have rooms of their own:
//!
//! - `state`: object slots, grounded actions, states and the effects under way in them;
//! - `goal`: the compiled goal and its test;
//! - `load`: building a problem from an environment;
//! - `ground`: valid actions, the validity test, action strings;
//! - `step`: the transition function.

mod goal;
mod ground;
mod load;
mod state;
mod step;

use std::collections::HashMap;
use std::fmt::Write as _;
use std::sync::Arc;

use crate::domain::{ActionCategory, BIND_SLOTS, Domain, Lit, MAX_ARITY, TypeIdx};

pub(crate) use goal::Goal;
pub use state::{Action, MAX_OBJECTS, ObjId, State, StepOutcome};
pub(crate) use state::{ActiveEffect, NONE, NodeState};

#[derive(Debug, Clone)]
pub(crate) struct ObjectInfo {
    pub name: String,
    pub ty: TypeIdx,
    /// Index into [`Domain::creation_bases`] for a creation slot; `None` for initial objects.
    pub creation_base: Option<u8>,
}

/// A problem: the domain, the objects of one environment, its initial state and goal.
#[derive(Debug, Clone)]
pub struct Problem {
    pub(crate) domain: Arc<Domain>,
    pub(crate) source: String,
    pub(crate) task: Option<String>,
    pub(crate) seed: Option<u64>,
    pub(crate) goal_description: String,
    pub(crate) objects: Vec<ObjectInfo>,
    /// Slot range per type.
    pub(crate) type_range: Vec<std::ops::Range<ObjId>>,
    /// Initial objects per type (the first slots of the range).
    pub(crate) type_initial: Vec<u16>,
    /// Creation slots per creation base, in creation order.
    pub(crate) creation_slots: Vec<Vec<ObjId>>,
    pub(crate) pred_stride: Vec<[u32; MAX_ARITY]>,
    /// Per predicate, where its block of bits starts minus the sum over its arguments of
    /// the type's first slot times the stride (wrapping), so that the bit of `p(args)` is
    /// `origin + sum(args[i] * stride[i])` with object slots, not indices within a type.
    pub(crate) pred_origin: Vec<usize>,
    pub(crate) initial: State,
    pub(crate) goal: Goal,
    pub(crate) name_to_obj: HashMap<String, ObjId>,
    pub(crate) step_limit: Option<u32>,
    pub(crate) config_optimal_steps: Option<u32>,
    pub(crate) category_override: HashMap<String, ActionCategory>,
}

impl Problem {
    /// Size of Robotouille's goal disjunction: injective assignments per kind, product
    /// over kinds (shadowed kinds ignored).
    pub fn goal_conjunctions(&self) -> u128 {
        self.goal.conjunction_count()
    }

    /// The bit of the ground predicate `p(args)`. Arguments must have the right types.
    #[inline]
    pub(crate) fn atom(&self, p: u16, args: &[ObjId]) -> usize {
        let stride = &self.pred_stride[p as usize];
        let mut bit = self.pred_origin[p as usize];
        for (i, &a) in args.iter().enumerate() {
            bit = bit.wrapping_add(a as usize * stride[i] as usize);
        }
        bit
    }

    pub fn domain(&self) -> &Domain {
        &self.domain
    }

    /// Where the problem came from (file name or embedded instance path).
    pub fn source(&self) -> &str {
        &self.source
    }

    /// `synchronous/0_cheese_sandwich` and the like, when the environment names its task.
    pub fn task(&self) -> Option<&str> {
        self.task.as_deref()
    }

    /// The generation seed, when the environment is a seeded instance.
    pub fn seed(&self) -> Option<u64> {
        self.seed
    }

    /// The goal sentence shown to the agent.
    pub fn goal_description(&self) -> &str {
        &self.goal_description
    }

    /// The step limit of the evaluation (ceil of 1.5 x the task's configured optimal steps),
    /// when the problem belongs to an embedded benchmark task.
    pub fn step_limit(&self) -> Option<u32> {
        self.step_limit
    }

    /// Robotouille's per-task "optimal steps" (the basis of the step limit, not this
    /// instance's optimum).
    pub fn config_optimal_steps(&self) -> Option<u32> {
        self.config_optimal_steps
    }

    pub fn initial_state(&self) -> State {
        self.initial.clone()
    }

    /// Maps action names to categories, overriding the ones derived from the definitions.
    pub fn set_category_override(&mut self, action_name: &str, category: ActionCategory) {
        self.category_override
            .insert(action_name.to_owned(), category);
    }

    /// The action's category for the actuator's time model.
    pub fn category(&self, action: &Action) -> ActionCategory {
        let def = &self.domain.actions[action.def as usize];
        self.category_override
            .get(&def.name)
            .copied()
            .unwrap_or(def.category)
    }

    /// Name of an action definition (`move`, `pick-up-item`, ...).
    pub fn action_name(&self, action: &Action) -> &str {
        &self.domain.actions[action.def as usize].name
    }

    /// The object name of a slot.
    pub fn object_name(&self, obj: ObjId) -> &str {
        &self.objects[obj as usize].name
    }

    /// The objects the action is grounded with, in parameter order.
    pub fn action_objects<'a>(&self, action: &'a Action) -> &'a [ObjId] {
        let n = self.domain.actions[action.def as usize].param_names.len();
        &action.args[..n]
    }

    /// Looks an object up by name (`table1`, `water1`).
    pub fn object_by_name(&self, name: &str) -> Option<ObjId> {
        self.name_to_obj.get(name).copied()
    }

    /// Whether the object slot exists in `state` (initial objects always do).
    #[inline]
    pub fn exists(&self, state: &State, obj: ObjId) -> bool {
        match self.objects.get(obj as usize) {
            Some(o) if o.creation_base.is_none() => true,
            Some(_) => state.created.contains(&obj),
            None => false,
        }
    }

    /// Existing objects in state order: the initial objects type by type, then the
    /// created ones in creation order.
    pub fn state_objects<'a>(&'a self, state: &'a State) -> impl Iterator<Item = ObjId> + 'a {
        self.type_range
            .iter()
            .zip(&self.type_initial)
            .flat_map(|(r, n)| r.start..r.start + n)
            .chain(state.created.iter().copied())
    }

    /// Existing objects of one type in state order.
    #[inline]
    pub(crate) fn objects_of_type<'a>(
        &'a self,
        state: &'a State,
        ty: TypeIdx,
    ) -> impl Iterator<Item = ObjId> + 'a {
        let r = &self.type_range[ty as usize];
        let initial = r.start..r.start + self.type_initial[ty as usize];
        initial.chain(
            state
                .created
                .iter()
                .copied()
                .filter(move |&o| self.objects[o as usize].ty == ty),
        )
    }

    /// The bit of `lit` with its arguments from `bind`, or `None` when one is unbound.
    #[inline]
    fn lit_bit(&self, lit: &Lit, bind: &[ObjId]) -> Option<usize> {
        let stride = &self.pred_stride[lit.pred as usize];
        let mut bit = self.pred_origin[lit.pred as usize];
        for i in 0..lit.arity as usize {
            let o = bind[lit.args[i] as usize];
            if o == NONE {
                return None;
            }
            bit = bit.wrapping_add(o as usize * stride[i] as usize);
        }
        Some(bit)
    }

    /// Whether `lit` holds with its arguments from `bind` (action parameters, maybe
    /// followed by the created object). A literal with an unbound argument or naming one
    /// object twice is false.
    #[inline]
    pub(crate) fn lit_holds(&self, state: &State, lit: &Lit, bind: &[ObjId]) -> bool {
        let truth = !lit.degenerate && self.lit_bit(lit, bind).is_some_and(|b| state.get(b));
        truth == lit.value
    }

    /// Whether the goal holds: some injective binding of the goal's variables (per kind)
    /// makes every goal literal true.
    pub fn is_goal(&self, state: &State) -> bool {
        self.goal.holds(|p, args| state.get(self.atom(p, args)))
    }

    /// Every true ground predicate as `name(arg1, arg2)`, sorted as plain strings (the
    /// `true_predicates` of Robotouille's trace records).
    pub fn true_predicates(&self, state: &State) -> Vec<String> {
        let mut out = Vec::new();
        self.for_each_true_atom(state, |p, args| {
            let mut s = self.domain.predicates[p as usize].name.clone();
            s.push('(');
            for (i, a) in args.iter().enumerate() {
                if i > 0 {
                    s.push_str(", ");
                }
                s.push_str(self.object_name(*a));
            }
            s.push(')');
            out.push(s);
        });
        out.sort();
        out
    }

    /// Calls `f` for every true ground predicate, predicates in domain order and arguments
    /// in product order over existing objects in state order.
    pub(crate) fn for_each_true_atom(&self, state: &State, mut f: impl FnMut(u16, &[ObjId])) {
        let order: Vec<ObjId> = self.state_objects(state).collect();
        for (pi, p) in self.domain.predicates.iter().enumerate() {
            let per_slot: Vec<Vec<ObjId>> = p
                .params
                .iter()
                .map(|&t| {
                    order
                        .iter()
                        .copied()
                        .filter(|&o| self.objects[o as usize].ty == t)
                        .collect()
                })
                .collect();
            if per_slot.iter().any(|v| v.is_empty()) {
                continue;
            }
            let mut idx = vec![0usize; per_slot.len()];
            let mut args = vec![0 as ObjId; per_slot.len()];
            'tuples: loop {
                for (i, &j) in idx.iter().enumerate() {
                    args[i] = per_slot[i][j];
                }
                let distinct =
                    (0..args.len()).all(|i| (i + 1..args.len()).all(|j| args[i] != args[j]));
                if distinct && state.get(self.atom(pi as u16, &args)) {
                    f(pi as u16, &args);
                }
                // Advance the mixed-radix counter, last slot fastest.
                let mut k = per_slot.len();
                loop {
                    if k == 0 {
                        break 'tuples;
                    }
                    k -= 1;
                    idx[k] += 1;
                    if idx[k] < per_slot[k].len() {
                        continue 'tuples;
                    }
                    idx[k] = 0;
                }
            }
        }
    }

    /// Writes a bound literal as `name(arg, ...)`; unbound arguments print as `?`.
    pub(crate) fn lit_text(&self, lit: &Lit, bind: &[ObjId; BIND_SLOTS], out: &mut String) {
        out.push_str(&self.domain.predicates[lit.pred as usize].name);
        out.push('(');
        for i in 0..lit.arity as usize {
            if i > 0 {
                out.push_str(", ");
            }
            let o = bind[lit.args[i] as usize];
            if o == NONE {
                out.push('?');
            } else {
                let _ = write!(out, "{}", self.object_name(o));
            }
        }
        out.push(')');
    }
}
