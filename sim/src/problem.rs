//! A loaded problem (domain + environment), its states, and the transition function.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::sync::Arc;

use crate::domain::{
    ActionCategory, ActionDef, BIND_SLOTS, CREATED_SLOT, DELAYED_GOAL_TIME, Domain, EffectKind,
    Lit, MAX_ARITY, MAX_EFFECT_NODES, MAX_PARAMS, PLAYER_TYPE, REPETITIVE_GOAL_REPETITIONS,
    TypeIdx,
};
use crate::error::{LoadError, ParseActionError, StepError};
use crate::goal::Goal;
use crate::json::EnvJson;

/// Index of an object slot in a problem. Slots are grouped by type in domain order; each
/// type's initial objects come first, then the slots reserved for objects created later.
pub type ObjId = u16;
pub(crate) const NONE: ObjId = ObjId::MAX;

/// Most objects (initial plus reserved creation slots) a problem may have.
pub const MAX_OBJECTS: usize = 1024;

#[derive(Debug, Clone)]
pub(crate) struct ObjectInfo {
    pub name: String,
    pub ty: TypeIdx,
    /// Index into [`Domain::creation_bases`] for a creation slot; `None` for initial objects.
    pub creation_base: Option<u8>,
}

/// A grounded action: an action definition and one object per parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Action {
    pub(crate) def: u8,
    pub(crate) args: [ObjId; MAX_PARAMS],
}

impl Action {
    /// Index of the action definition in domain order.
    pub fn definition_index(&self) -> usize {
        self.def as usize
    }
}

/// Per-node progress of a bound special effect.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub(crate) struct NodeState {
    pub counter: u8,
    pub completed: bool,
}

/// A special effect in the state's active list.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) struct ActiveEffect {
    pub action: u8,
    pub tree: u8,
    /// Objects bound to the tree's identity slots and to the created-object slot; other
    /// slots are `NONE`.
    pub bind: [ObjId; BIND_SLOTS],
    pub nodes: [NodeState; MAX_EFFECT_NODES],
}

impl ActiveEffect {
    fn same_effect(&self, other: &ActiveEffect) -> bool {
        self.action == other.action
            && self.tree == other.tree
            && self.bind[..MAX_PARAMS] == other.bind[..MAX_PARAMS]
    }
}

/// A world state: the true ground predicates, the active special effects (timers) in list
/// order, the objects created so far and whose turn it is. Clone is a few small copies;
/// equality and hash cover everything that influences the future.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct State {
    pub(crate) bits: Box<[u64]>,
    pub(crate) effects: Vec<ActiveEffect>,
    pub(crate) created: Vec<ObjId>,
    pub(crate) turn: u8,
}

impl State {
    /// A stable 64-bit fingerprint (FNV-1a over the state's contents), equal for equal
    /// states on every platform and run; meant for publishing and logging, not as a proof
    /// of equality.
    pub fn fingerprint(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |v: u64| {
            for b in v.to_le_bytes() {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        for w in self.bits.iter() {
            eat(*w);
        }
        for e in &self.effects {
            eat(u64::from(e.action) | (u64::from(e.tree) << 8));
            for b in e.bind {
                eat(u64::from(b));
            }
            for n in e.nodes {
                eat(u64::from(n.counter) | (u64::from(n.completed) << 8));
            }
        }
        for c in &self.created {
            eat(u64::from(*c));
        }
        eat(u64::from(self.turn));
        h
    }

    /// Reserves room so that stepping this state in place never allocates: the effect
    /// list can hold `effects` entries and the created list `created` entries.
    pub fn reserve(&mut self, effects: usize, created: usize) {
        self.effects
            .reserve(effects.saturating_sub(self.effects.len()));
        self.created
            .reserve(created.saturating_sub(self.created.len()));
    }

    /// Whether the true predicates and created objects equal `other`'s, ignoring timers.
    /// This is everything an observation text shows.
    pub fn same_observable(&self, other: &State) -> bool {
        self.bits == other.bits && self.created == other.created && self.turn == other.turn
    }

    pub(crate) fn get(&self, bit: usize) -> bool {
        self.bits[bit / 64] >> (bit % 64) & 1 == 1
    }

    fn set(&mut self, bit: usize, value: bool) {
        let mask = 1u64 << (bit % 64);
        if value {
            self.bits[bit / 64] |= mask;
        } else {
            self.bits[bit / 64] &= !mask;
        }
    }
}

/// What a successful step did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepOutcome {
    /// The goal holds after the step.
    pub done: bool,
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

/// Creation slots reserved per created base name: enough for every container to be filled
/// at every station twice over; a creation beyond this is a clear [`StepError`].
fn creation_capacity(containers: usize, stations: usize) -> usize {
    (2 * (containers + 1) * stations).clamp(4, 64)
}

impl Problem {
    /// Builds a problem from an environment JSON text (a Robotouille base task or a
    /// generated instance). `file` names the source in errors.
    pub fn from_env_json(domain: Arc<Domain>, file: &str, text: &str) -> Result<Self, LoadError> {
        let env: EnvJson = crate::json::parse(file, text)?;
        Self::from_env(domain, file, env)
    }

    fn from_env(domain: Arc<Domain>, file: &str, env: EnvJson) -> Result<Self, LoadError> {
        let invalid = |used_in: String, message: String| LoadError::Invalid {
            file: file.to_owned(),
            used_in,
            message,
        };
        let ty = |name: &str| {
            domain
                .type_index(name)
                .ok_or_else(|| LoadError::UnknownObjectType {
                    file: file.to_owned(),
                    name: name.to_owned(),
                    used_in: "the environment".to_owned(),
                })
        };
        struct Ent {
            kind: String,
            x: i64,
            y: i64,
            level: i64,
            preds: Vec<String>,
            dir: [i64; 2],
        }
        let to_ents = |v: &[crate::json::EntityJson]| -> Vec<Ent> {
            v.iter()
                .map(|e| Ent {
                    kind: e.name.clone(),
                    x: e.x,
                    y: e.y,
                    level: e.stack_level,
                    preds: e.predicates.clone(),
                    dir: [0, 0],
                })
                .collect()
        };
        let mut fields: Vec<(&str, Vec<Ent>)> = vec![
            ("station", to_ents(&env.stations)),
            ("item", to_ents(&env.items)),
            (
                "player",
                env.players
                    .iter()
                    .map(|p| Ent {
                        kind: p.name.clone(),
                        x: p.x,
                        y: p.y,
                        level: 0,
                        preds: Vec::new(),
                        dir: p.direction,
                    })
                    .collect(),
            ),
            ("container", to_ents(&env.containers)),
            ("meal", to_ents(&env.meals)),
        ];
        for (_, ents) in &mut fields {
            ents.sort_by_key(|e| (e.x, e.y));
        }
        for (field, _) in &fields {
            ty(field)?;
        }
        if domain.types.len() != fields.len()
            || fields
                .iter()
                .zip(&domain.types)
                .any(|((f, _), t)| *f != t.as_str())
        {
            return Err(invalid(
                "object_types".into(),
                format!(
                    "environments need the object types station, item, player, container, meal; the domain has {:?}",
                    domain.types
                ),
            ));
        }

        let ncontainers = env.containers.len();
        let nstations = env.stations.len();
        let cap = creation_capacity(ncontainers, nstations);

        // Lay out object slots type by type.
        let mut objects = Vec::new();
        let mut type_range = Vec::new();
        let mut type_initial = Vec::new();
        let mut creation_slots = vec![Vec::new(); domain.creation_bases.len()];
        let mut field_ids: Vec<Vec<ObjId>> = Vec::new();
        for (ti, (_, ents)) in fields.iter().enumerate() {
            let start = objects.len() as ObjId;
            let mut counters: HashMap<&str, u32> = HashMap::new();
            let mut ids = Vec::new();
            for e in ents {
                let n = counters.entry(e.kind.as_str()).or_insert(0);
                *n += 1;
                ids.push(objects.len() as ObjId);
                objects.push(ObjectInfo {
                    name: format!("{}{}", e.kind, n),
                    ty: ti as TypeIdx,
                    creation_base: None,
                });
            }
            type_initial.push(ents.len() as u16);
            for (bi, (base, bty)) in domain.creation_bases.iter().enumerate() {
                if *bty as usize != ti {
                    continue;
                }
                // Created names continue after the largest numeric suffix already in use.
                let max_suffix = objects[start as usize..]
                    .iter()
                    .filter_map(|o| o.name.strip_prefix(base.as_str()))
                    .filter_map(|s| s.parse::<u32>().ok())
                    .max()
                    .unwrap_or(0);
                for k in 0..cap {
                    creation_slots[bi].push(objects.len() as ObjId);
                    objects.push(ObjectInfo {
                        name: format!("{base}{}", max_suffix as usize + 1 + k),
                        ty: ti as TypeIdx,
                        creation_base: Some(bi as u8),
                    });
                }
            }
            type_range.push(start..objects.len() as ObjId);
            field_ids.push(ids);
        }
        if objects.len() > MAX_OBJECTS {
            return Err(invalid(
                "the environment".into(),
                format!(
                    "{} object slots exceed the limit of {MAX_OBJECTS}",
                    objects.len()
                ),
            ));
        }

        // Ground-predicate layout: a dense mixed-radix block per predicate.
        let mut pred_origin = Vec::new();
        let mut pred_stride = Vec::new();
        let mut nbits = 0usize;
        for p in &domain.predicates {
            let mut stride = [0u32; MAX_ARITY];
            let mut size = 1usize;
            let mut origin = nbits;
            for (i, t) in p.params.iter().enumerate().rev() {
                stride[i] = size as u32;
                let r = &type_range[*t as usize];
                origin = origin.wrapping_sub(r.start as usize * size);
                size *= r.len();
            }
            pred_origin.push(origin);
            pred_stride.push(stride);
            nbits += size;
        }
        let nwords = nbits.div_ceil(64).max(1);
        let name_to_obj = objects
            .iter()
            .enumerate()
            .map(|(i, o)| (o.name.clone(), i as ObjId))
            .collect();

        let mut problem = Problem {
            domain: domain.clone(),
            source: file.to_owned(),
            task: env.task.clone(),
            seed: env.seed,
            goal_description: env.goal_description.clone(),
            objects,
            type_range,
            type_initial,
            creation_slots,
            pred_stride,
            pred_origin,
            initial: State {
                bits: vec![0u64; nwords].into_boxed_slice(),
                effects: Vec::new(),
                created: Vec::new(),
                turn: 0,
            },
            goal: Goal::empty(),
            name_to_obj,
            step_limit: None,
            config_optimal_steps: None,
            category_override: HashMap::new(),
        };

        // Initial true predicates (Robotouille's builder).
        let mut state = problem.initial.clone();
        let pred = |name: &str, used_in: &str| -> Result<u16, LoadError> {
            domain
                .pred_by_name
                .get(name)
                .copied()
                .ok_or_else(|| LoadError::UnknownPredicate {
                    file: file.to_owned(),
                    name: name.to_owned(),
                    used_in: used_in.to_owned(),
                })
        };
        let set = |state: &mut State, p: u16, args: &[ObjId]| {
            let bit = problem.atom(p, args);
            state.set(bit, true);
        };
        for (fi, (field, ents)) in fields.iter().enumerate() {
            for (e, &id) in ents.iter().zip(&field_ids[fi]) {
                let used_in = format!("{field} `{}`", problem.objects[id as usize].name);
                set(&mut state, pred(&format!("is{}", e.kind), &used_in)?, &[id]);
                for extra in &e.preds {
                    let p = pred(extra, &format!("the predicates of {used_in}"))?;
                    if domain.predicates[p as usize].params.len() != 1 {
                        return Err(invalid(
                            used_in.clone(),
                            format!("`{extra}` is not a unary predicate"),
                        ));
                    }
                    set(&mut state, p, &[id]);
                }
            }
        }
        let at = |fi: usize, x: i64, y: i64| -> Vec<usize> {
            fields[fi]
                .1
                .iter()
                .enumerate()
                .filter(|(_, e)| e.x == x && e.y == y)
                .map(|(i, _)| i)
                .collect()
        };
        let (st, it, pl, co, me) = (0, 1, 2, 3, 4);
        let p_in = pred("in", "containers")?;
        let p_cempty = pred("container_empty", "containers")?;
        for (ci, c) in fields[co].1.iter().enumerate() {
            let cid = field_ids[co][ci];
            let meals = at(me, c.x, c.y);
            if meals.is_empty() {
                set(&mut state, p_cempty, &[cid]);
            }
            for m in meals {
                set(&mut state, p_in, &[field_ids[me][m], cid]);
            }
        }
        let p_loc = pred("loc", "stations")?;
        let p_vacant = pred("vacant", "stations")?;
        let p_item_at = pred("item_at", "stations")?;
        let p_container_at = pred("container_at", "stations")?;
        let p_station_empty = pred("station_empty", "stations")?;
        let p_item_on = pred("item_on", "stations")?;
        let p_atop = pred("atop", "stations")?;
        let p_clear = pred("clear", "stations")?;
        for (si, s) in fields[st].1.iter().enumerate() {
            let sid = field_ids[st][si];
            let mut occupied = false;
            for (pi, p) in fields[pl].1.iter().enumerate() {
                if p.x + p.dir[0] == s.x && p.y + p.dir[1] == s.y {
                    set(&mut state, p_loc, &[field_ids[pl][pi], sid]);
                    occupied = true;
                }
            }
            if !occupied {
                set(&mut state, p_vacant, &[sid]);
            }
            let items = at(it, s.x, s.y);
            let containers = at(co, s.x, s.y);
            for &i in &items {
                set(&mut state, p_item_at, &[field_ids[it][i], sid]);
            }
            for &c in &containers {
                set(&mut state, p_container_at, &[field_ids[co][c], sid]);
            }
            if items.is_empty() && containers.is_empty() {
                set(&mut state, p_station_empty, &[sid]);
            }
            let mut stack = items.clone();
            stack.sort_by_key(|&i| fields[it].1[i].level);
            if let Some(&bottom) = stack.first() {
                set(&mut state, p_item_on, &[field_ids[it][bottom], sid]);
            }
            for pair in stack.windows(2) {
                set(
                    &mut state,
                    p_atop,
                    &[field_ids[it][pair[1]], field_ids[it][pair[0]]],
                );
            }
            if let Some(&top) = stack.last() {
                set(&mut state, p_clear, &[field_ids[it][top]]);
            }
        }
        let p_has_item = pred("has_item", "players")?;
        let p_has_container = pred("has_container", "players")?;
        let p_nothing = pred("nothing", "players")?;
        for (pi, p) in fields[pl].1.iter().enumerate() {
            let pid = field_ids[pl][pi];
            if let Some(&i) = at(it, p.x, p.y).first() {
                set(&mut state, p_has_item, &[pid, field_ids[it][i]]);
            } else if let Some(&c) = at(co, p.x, p.y).first() {
                set(&mut state, p_has_container, &[pid, field_ids[co][c]]);
            } else {
                set(&mut state, p_nothing, &[pid]);
            }
        }
        problem.initial = state;
        problem.goal = Goal::compile(&problem, file, &env.goal)?;
        Ok(problem)
    }

    /// The bit of the ground predicate `p(args)`. Arguments must have the right types.
    /// Size of Robotouille's goal disjunction: injective assignments per kind, product
    /// over kinds (shadowed kinds ignored).
    pub fn goal_conjunctions(&self) -> u128 {
        self.goal.conjunction_count()
    }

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

    /// The player whose turn it is, or `None` in a domain without players.
    fn current_player(&self, state: &State) -> Option<ObjId> {
        let r = self.type_range.get(PLAYER_TYPE as usize)?;
        let n = self.type_initial[PLAYER_TYPE as usize];
        (n > 0).then(|| r.start + (state.turn as u16 % n))
    }

    /// Every valid action in Robotouille's order: actions in domain order, groundings in
    /// Cartesian-product order over the parameters (first-appearance order), objects in
    /// state order.
    pub fn valid_actions(&self, state: &State) -> Vec<Action> {
        let mut out = Vec::new();
        self.for_each_valid_action(state, |a| out.push(a));
        out
    }

    /// Calls `f` for every valid action, in the order of [`Problem::valid_actions`],
    /// without allocating.
    pub fn for_each_valid_action(&self, state: &State, mut f: impl FnMut(Action)) {
        let player = self.current_player(state);
        for (ai, def) in self.domain.actions.iter().enumerate() {
            let args = [NONE; MAX_PARAMS];
            if !def.nullary.iter().all(|l| self.lit_holds(state, l, &args)) {
                continue;
            }
            Grounder {
                problem: self,
                state,
                def,
                player,
                action: Action {
                    def: ai as u8,
                    args,
                },
                f: &mut f,
            }
            .ground(0);
        }
    }

    /// The bit of `lit` for object `o` at argument `pos` is `base + o * stride` (wrapping),
    /// the other arguments taken from `args`; returns `(base, stride)`.
    fn lit_line(&self, lit: &Lit, pos: usize, args: &[ObjId; MAX_PARAMS]) -> (usize, usize) {
        let stride = &self.pred_stride[lit.pred as usize];
        let mut base = self.pred_origin[lit.pred as usize];
        for i in (0..lit.arity as usize).filter(|&i| i != pos) {
            base = base.wrapping_add(args[lit.args[i] as usize] as usize * stride[i] as usize);
        }
        (base, stride[pos] as usize)
    }

    /// Whether `action` is valid in `state`: its objects exist, are distinct, have the
    /// parameter types, and every precondition holds.
    pub fn is_valid(&self, state: &State, action: &Action) -> bool {
        let Some(def) = self.domain.actions.get(action.def as usize) else {
            return false;
        };
        let n = def.param_types.len();
        if action.args[n..].iter().any(|&a| a != NONE) {
            return false;
        }
        let player = self.current_player(state);
        for k in 0..n {
            let o = action.args[k];
            if o as usize >= self.objects.len()
                || self.objects[o as usize].ty != def.param_types[k]
                || !self.exists(state, o)
                || action.args[..k].contains(&o)
                || (def.param_types[k] == PLAYER_TYPE && player.is_some_and(|p| p != o))
            {
                return false;
            }
        }
        def.precons
            .iter()
            .all(|l| self.lit_holds(state, l, &action.args))
    }

    /// The action string exactly as Robotouille formats it.
    pub fn action_text(&self, action: &Action) -> String {
        let mut s = String::new();
        self.write_action_text(action, &mut s);
        s
    }

    /// Writes the action string into any `fmt::Write` (a fixed-capacity string, say).
    pub fn write_action_text(&self, action: &Action, out: &mut impl core::fmt::Write) {
        let def = &self.domain.actions[action.def as usize];
        def.template.render_with(out, |out, slot| {
            let o = action.args[slot];
            let name = if o == NONE { "?" } else { self.object_name(o) };
            let _ = out.write_str(name);
        });
    }

    /// The valid action whose string is exactly `text` (after trimming surrounding
    /// whitespace, as Robotouille's agent does).
    pub fn parse_action(&self, state: &State, text: &str) -> Result<Action, ParseActionError> {
        let wanted = text.trim();
        let mut found = None;
        let mut buf = String::new();
        self.for_each_valid_action(state, |a| {
            if found.is_none() {
                buf.clear();
                self.write_action_text(&a, &mut buf);
                if buf == wanted {
                    found = Some(a);
                }
            }
        });
        found.ok_or_else(|| self.not_valid(wanted))
    }

    /// Like [`Problem::parse_action`], but ignores case, runs of whitespace and
    /// surrounding punctuation or quotes.
    pub fn parse_action_tolerant(
        &self,
        state: &State,
        text: &str,
    ) -> Result<Action, ParseActionError> {
        if let Ok(a) = self.parse_action(state, text) {
            return Ok(a);
        }
        let wanted = normalize(text);
        let mut found = None;
        let mut buf = String::new();
        self.for_each_valid_action(state, |a| {
            if found.is_none() {
                buf.clear();
                self.write_action_text(&a, &mut buf);
                if normalize(&buf) == wanted {
                    found = Some(a);
                }
            }
        });
        found.ok_or_else(|| self.not_valid(text.trim()))
    }

    /// Parses an action string against the domain's templates whether or not the action
    /// is valid now. Parameters that the template does not show (fill-bowl's station and
    /// meal, say) are taken from the first grounding that matches the shown ones.
    pub fn parse_action_any(&self, state: &State, text: &str) -> Result<Action, ParseActionError> {
        let wanted = text.trim();
        if let Ok(a) = self.parse_action(state, wanted) {
            return Ok(a);
        }
        for (ai, def) in self.domain.actions.iter().enumerate() {
            let Some(slots) = def.template.match_text(wanted) else {
                continue;
            };
            let mut args = [NONE; MAX_PARAMS];
            let mut ok = true;
            for (slot, name) in slots {
                match self.object_by_name(name) {
                    Some(o) if self.objects[o as usize].ty == def.param_types[slot] => {
                        if args[slot] != NONE && args[slot] != o {
                            ok = false;
                        }
                        args[slot] = o;
                    }
                    _ => ok = false,
                }
            }
            if !ok {
                continue;
            }
            let n = def.param_types.len();
            if (0..n).all(|k| args[k] != NONE) {
                return Ok(Action {
                    def: ai as u8,
                    args,
                });
            }
            // Fill hidden parameters with the first existing objects of their type.
            for k in 0..n {
                if args[k] == NONE {
                    args[k] = self
                        .objects_of_type(state, def.param_types[k])
                        .find(|o| !args.contains(o))
                        .unwrap_or(NONE);
                }
            }
            if (0..n).all(|k| args[k] != NONE) {
                return Ok(Action {
                    def: ai as u8,
                    args,
                });
            }
        }
        Err(ParseActionError::Unknown {
            text: wanted.to_owned(),
        })
    }

    fn not_valid(&self, text: &str) -> ParseActionError {
        let known = self
            .domain
            .actions
            .iter()
            .any(|d| d.template.match_text(text).is_some());
        if known {
            ParseActionError::NotValidNow {
                text: text.to_owned(),
            }
        } else {
            ParseActionError::Unknown {
                text: text.to_owned(),
            }
        }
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

    /// Whether the goal holds: some injective binding of the goal's variables (per kind)
    /// makes every goal literal true.
    pub fn is_goal(&self, state: &State) -> bool {
        self.goal.holds(self, state)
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

/// Enumerates the valid groundings of one action definition by following its plan.
struct Grounder<'a, F> {
    problem: &'a Problem,
    state: &'a State,
    def: &'a ActionDef,
    player: Option<ObjId>,
    /// The grounding so far: parameters of later steps are `NONE`.
    action: Action,
    f: &'a mut F,
}

impl<F: FnMut(Action)> Grounder<'_, F> {
    /// Runs the plan's steps `step..` in every valid way, in Cartesian-product order over
    /// objects in state order, and calls `f` for each complete grounding.
    fn ground(&mut self, step: usize) {
        let (p, state) = (self.problem, self.state);
        let Some(plan) = self.def.ground.get(step) else {
            (self.f)(self.action);
            return;
        };
        let ty = plan.ty;
        if ty == PLAYER_TYPE
            && let Some(player) = self.player
        {
            // Only the player whose turn it is can act.
            self.try_bind(step, player, true);
            return;
        }
        let Some((lit, pos)) = plan.source else {
            // No precondition to read candidates from: try every existing object.
            for obj in p.objects_of_type(state, ty) {
                self.try_bind(step, obj, true);
            }
            return;
        };
        // Candidates make the source literal true: read its bits with the other arguments
        // bound, initial objects first (slot order is state order), then the created ones
        // in creation order.
        let (base, stride) = p.lit_line(&lit, pos as usize, &self.action.args);
        let start = p.type_range[ty as usize].start;
        let initial = p.type_initial[ty as usize] as usize;
        let first = base.wrapping_add(start as usize * stride);
        if stride == 1 {
            for_each_set_bit(&state.bits, first, initial, |i| {
                self.try_bind(step, start + i as ObjId, false);
            });
        } else {
            for i in 0..initial {
                if state.get(first + i * stride) {
                    self.try_bind(step, start + i as ObjId, false);
                }
            }
        }
        for &obj in &state.created {
            if p.objects[obj as usize].ty == ty
                && state.get(base.wrapping_add(obj as usize * stride))
            {
                self.try_bind(step, obj, false);
            }
        }
    }

    /// Binds the parameter of `step` to `obj` if that keeps the grounding valid so far
    /// (distinct objects, the step's checks, and its source literal unless `obj` was read
    /// from it), then runs the remaining steps.
    fn try_bind(&mut self, step: usize, obj: ObjId, check_source: bool) {
        let plan = &self.def.ground[step];
        let args = &mut self.action.args;
        if plan.distinct_from.iter().any(|&j| args[j as usize] == obj) {
            return;
        }
        args[plan.param as usize] = obj;
        let holds = |l: &Lit| self.problem.lit_holds(self.state, l, &self.action.args);
        let valid = (!check_source || plan.source.is_none_or(|(l, _)| holds(&l)))
            && plan.checks.iter().all(holds);
        if valid {
            self.ground(step + 1);
        }
        self.action.args[plan.param as usize] = NONE;
    }
}

/// Calls `f(i)` for every set bit `start + i` with `i < len`, in increasing order.
fn for_each_set_bit(bits: &[u64], start: usize, len: usize, mut f: impl FnMut(usize)) {
    let end = start + len;
    let mut w = start / 64;
    while w * 64 < end {
        let lo = w * 64;
        let mut word = bits[w];
        if lo < start {
            word &= !0u64 << (start - lo);
        }
        if end - lo < 64 {
            word &= (1u64 << (end - lo)) - 1;
        }
        while word != 0 {
            f(lo + word.trailing_zeros() as usize - start);
            word &= word - 1;
        }
        w += 1;
    }
}

fn normalize(text: &str) -> String {
    let trimmed = text
        .trim()
        .trim_matches(|c: char| c.is_ascii_punctuation() || c.is_whitespace());
    trimmed
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .to_lowercase()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition of the order: every tuple of existing objects, parameters in order
    /// and the last one fastest, kept when `is_valid`.
    fn reference_valid_actions(p: &Problem, state: &State) -> Vec<Action> {
        let mut out = Vec::new();
        for (ai, def) in p.domain.actions.iter().enumerate() {
            let per_param: Vec<Vec<ObjId>> = def
                .param_types
                .iter()
                .map(|&t| p.objects_of_type(state, t).collect())
                .collect();
            let mut tuples = vec![Vec::new()];
            for objs in &per_param {
                tuples = tuples
                    .iter()
                    .flat_map(|t| objs.iter().map(move |&o| [t.clone(), vec![o]].concat()))
                    .collect();
            }
            for t in tuples {
                let mut action = Action {
                    def: ai as u8,
                    args: [NONE; MAX_PARAMS],
                };
                action.args[..t.len()].copy_from_slice(&t);
                if p.is_valid(state, &action) {
                    out.push(action);
                }
            }
        }
        out
    }

    #[test]
    fn grounding_matches_the_cartesian_product_on_planner_and_random_walks() {
        for (i, (task, seed)) in Problem::instance_names().into_iter().enumerate() {
            let p = Problem::load_instance(&task, Some(seed)).unwrap();
            let mut planner = crate::plan::FastPlanner::new(&p);
            let mut rng = 0x2545_f491_4f6c_dd1d_u64 ^ i as u64;
            for walk in 0..2 {
                let mut s = p.initial_state();
                for _ in 0..p.step_limit().unwrap_or(40).min(60) {
                    let valid = p.valid_actions(&s);
                    assert_eq!(valid, reference_valid_actions(&p, &s), "{task} {seed}");
                    let a = if walk == 0 {
                        match planner.next_action(&s).unwrap() {
                            Some(a) => a,
                            None => break,
                        }
                    } else {
                        rng ^= rng << 13;
                        rng ^= rng >> 7;
                        rng ^= rng << 17;
                        valid[(rng % valid.len() as u64) as usize]
                    };
                    if p.step(&mut s, &a).unwrap().done {
                        break;
                    }
                }
            }
        }
    }
}
