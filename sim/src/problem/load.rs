//! Loading a problem from an environment: the object slots, the layout of the ground
//! predicates' bits, the initial state and the goal.

use std::collections::HashMap;
use std::sync::Arc;

use super::goal::{Goal, GoalLit, GoalVar, MAX_GOAL_VARS};
use super::{MAX_OBJECTS, ObjId, ObjectInfo, Problem, State};
use crate::domain::{Domain, MAX_ARITY, TypeIdx};
use crate::error::LoadError;
use crate::json::{EntityJson, EnvJson, GoalLiteralJson};

/// Creation slots reserved per created base name: enough for every container to be filled
/// at every station twice over; a creation beyond this is a clear
/// [`StepError`](crate::StepError).
fn creation_capacity(containers: usize, stations: usize) -> usize {
    (2 * (containers + 1) * stations).clamp(4, 64)
}

/// Positions in [`Fields`], which are also the domain's type indices (checked on load).
const STATION: usize = 0;
const ITEM: usize = 1;
const PLAYER: usize = 2;
const CONTAINER: usize = 3;
const MEAL: usize = 4;

/// One entity of the environment, whatever its type.
struct Ent {
    kind: String,
    x: i64,
    y: i64,
    level: i64,
    preds: Vec<String>,
    dir: [i64; 2],
}

/// The environment's entities per object type (type name, entities), in the domain's type
/// order, each type's entities in position order (Robotouille's object order).
type Fields<'e> = [(&'e str, Vec<Ent>)];

/// The entities of `env` as [`Fields`].
fn entities(env: &EnvJson) -> Vec<(&'static str, Vec<Ent>)> {
    let to_ents = |v: &[EntityJson]| -> Vec<Ent> {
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
    fields
}

/// The object slots of a problem, laid out type by type.
struct Slots {
    objects: Vec<ObjectInfo>,
    type_range: Vec<std::ops::Range<ObjId>>,
    type_initial: Vec<u16>,
    creation_slots: Vec<Vec<ObjId>>,
    /// Per field, the slot of each entity.
    field_ids: Vec<Vec<ObjId>>,
}

/// The ground-predicate layout: a dense mixed-radix block per predicate, as
/// (`pred_origin`, `pred_stride`, words of a state's bits), as `Problem` keeps it.
fn bit_layout(
    domain: &Domain,
    type_range: &[std::ops::Range<ObjId>],
) -> (Vec<usize>, Vec<[u32; MAX_ARITY]>, usize) {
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
    (pred_origin, pred_stride, nwords)
}

/// What the loading steps share: the domain, and the file that errors name.
struct Loader<'a> {
    domain: &'a Domain,
    file: &'a str,
}

impl Loader<'_> {
    fn invalid(&self, used_in: String, message: String) -> LoadError {
        LoadError::Invalid {
            file: self.file.to_owned(),
            used_in,
            message,
        }
    }

    fn pred(&self, name: &str, used_in: &str) -> Result<u16, LoadError> {
        self.domain
            .pred_by_name
            .get(name)
            .copied()
            .ok_or_else(|| LoadError::UnknownPredicate {
                file: self.file.to_owned(),
                name: name.to_owned(),
                used_in: used_in.to_owned(),
            })
    }

    /// The domain has the environment's object types, in the environment's order.
    fn check_types(&self, fields: &Fields<'_>) -> Result<(), LoadError> {
        let domain = self.domain;
        for (field, _) in fields {
            domain
                .type_index(field)
                .ok_or_else(|| LoadError::UnknownObjectType {
                    file: self.file.to_owned(),
                    name: (*field).to_owned(),
                    used_in: "the environment".to_owned(),
                })?;
        }
        if domain.types.len() != fields.len()
            || fields
                .iter()
                .zip(&domain.types)
                .any(|((f, _), t)| *f != t.as_str())
        {
            return Err(self.invalid(
                "object_types".into(),
                format!(
                    "environments need the object types station, item, player, container, meal; the domain has {:?}",
                    domain.types
                ),
            ));
        }
        Ok(())
    }

    /// Lays out object slots type by type: each type's entities, then `cap` creation slots
    /// per creation base of the type.
    fn lay_out_objects(&self, fields: &Fields<'_>, cap: usize) -> Result<Slots, LoadError> {
        let domain = self.domain;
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
            return Err(self.invalid(
                "the environment".into(),
                format!(
                    "{} object slots exceed the limit of {MAX_OBJECTS}",
                    objects.len()
                ),
            ));
        }
        Ok(Slots {
            objects,
            type_range,
            type_initial,
            creation_slots,
            field_ids,
        })
    }
}

impl Problem {
    /// Builds a problem from an environment JSON text (a Robotouille base task or a
    /// generated instance). `file` names the source in errors.
    pub fn from_env_json(domain: Arc<Domain>, file: &str, text: &str) -> Result<Self, LoadError> {
        let env: EnvJson = crate::json::parse(file, text)?;
        Self::from_env(domain, file, env)
    }

    fn from_env(domain: Arc<Domain>, file: &str, env: EnvJson) -> Result<Self, LoadError> {
        let load = Loader {
            domain: &domain,
            file,
        };
        let fields = entities(&env);
        load.check_types(&fields)?;
        let cap = creation_capacity(env.containers.len(), env.stations.len());
        let Slots {
            objects,
            type_range,
            type_initial,
            creation_slots,
            field_ids,
        } = load.lay_out_objects(&fields, cap)?;
        let (pred_origin, pred_stride, nwords) = bit_layout(&domain, &type_range);
        let mut name_to_obj = HashMap::with_capacity(objects.len());
        let mut twice = None;
        for (i, o) in objects.iter().enumerate() {
            if name_to_obj.insert(o.name.clone(), i as ObjId).is_some() && twice.is_none() {
                twice = Some(o.name.clone());
            }
        }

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
        let mut facts = InitialFacts {
            problem: &problem,
            load: &load,
            fields: &fields,
            ids: &field_ids,
            state: problem.initial.clone(),
        };
        facts.kinds()?;
        if let Some(name) = twice {
            // Kinds `table` and `table1` both give a `table11`: a name must say which.
            return Err(load.invalid(
                "the environment".into(),
                format!("two objects are named `{name}`"),
            ));
        }
        facts.containers()?;
        facts.stations()?;
        facts.players()?;
        problem.initial = facts.state;
        problem.goal = compile_goal(&problem, file, &env.goal)?;
        Ok(problem)
    }
}

/// Writes the initial true predicates (Robotouille's builder) into `state`.
struct InitialFacts<'a> {
    problem: &'a Problem,
    load: &'a Loader<'a>,
    fields: &'a Fields<'a>,
    /// Per field, the slot of each entity.
    ids: &'a [Vec<ObjId>],
    state: State,
}

impl InitialFacts<'_> {
    fn set(&mut self, p: u16, args: &[ObjId]) {
        let bit = self.problem.atom(p, args);
        self.state.set(bit, true);
    }

    /// The entities of field `fi` at position (x, y).
    fn at(&self, fi: usize, x: i64, y: i64) -> Vec<usize> {
        self.fields[fi]
            .1
            .iter()
            .enumerate()
            .filter(|(_, e)| e.x == x && e.y == y)
            .map(|(i, _)| i)
            .collect()
    }

    /// Each entity's kind (`isstation`, ...) and the unary predicates listed with it.
    fn kinds(&mut self) -> Result<(), LoadError> {
        let (load, fields, ids) = (self.load, self.fields, self.ids);
        for (fi, (field, ents)) in fields.iter().enumerate() {
            for (e, &id) in ents.iter().zip(&ids[fi]) {
                let used_in = format!("{field} `{}`", self.problem.objects[id as usize].name);
                let ty = self.problem.objects[id as usize].ty;
                // A predicate about another type's objects (an item named `table`, a
                // station with the predicate `iscooked`) has no bit for this object.
                let about = |p: u16| load.domain.predicates[p as usize].params.as_slice() == [ty];
                let is_kind = load.pred(&format!("is{}", e.kind), &used_in)?;
                if !about(is_kind) {
                    return Err(load.invalid(
                        used_in.clone(),
                        format!("`{}` is not a kind of {field}", e.kind),
                    ));
                }
                self.set(is_kind, &[id]);
                for extra in &e.preds {
                    let p = load.pred(extra, &format!("the predicates of {used_in}"))?;
                    if !about(p) {
                        return Err(load.invalid(
                            used_in.clone(),
                            format!("`{extra}` is not a unary predicate about a {field}"),
                        ));
                    }
                    self.set(p, &[id]);
                }
            }
        }
        Ok(())
    }

    /// The meals in each container, or its being empty.
    fn containers(&mut self) -> Result<(), LoadError> {
        let (fields, ids) = (self.fields, self.ids);
        let p_in = self.load.pred("in", "containers")?;
        let p_cempty = self.load.pred("container_empty", "containers")?;
        for (ci, c) in fields[CONTAINER].1.iter().enumerate() {
            let cid = ids[CONTAINER][ci];
            let meals = self.at(MEAL, c.x, c.y);
            if meals.is_empty() {
                self.set(p_cempty, &[cid]);
            }
            for m in meals {
                self.set(p_in, &[ids[MEAL][m], cid]);
            }
        }
        Ok(())
    }

    /// Per station: the player facing it, the items (a stack ordered by stack level) and
    /// containers on it.
    fn stations(&mut self) -> Result<(), LoadError> {
        let (load, fields, ids) = (self.load, self.fields, self.ids);
        let p_loc = load.pred("loc", "stations")?;
        let p_vacant = load.pred("vacant", "stations")?;
        let p_item_at = load.pred("item_at", "stations")?;
        let p_container_at = load.pred("container_at", "stations")?;
        let p_station_empty = load.pred("station_empty", "stations")?;
        let p_item_on = load.pred("item_on", "stations")?;
        let p_atop = load.pred("atop", "stations")?;
        let p_clear = load.pred("clear", "stations")?;
        for (si, s) in fields[STATION].1.iter().enumerate() {
            let sid = ids[STATION][si];
            let mut occupied = false;
            for (pi, p) in fields[PLAYER].1.iter().enumerate() {
                if p.x + p.dir[0] == s.x && p.y + p.dir[1] == s.y {
                    self.set(p_loc, &[ids[PLAYER][pi], sid]);
                    occupied = true;
                }
            }
            if !occupied {
                self.set(p_vacant, &[sid]);
            }
            let items = self.at(ITEM, s.x, s.y);
            let containers = self.at(CONTAINER, s.x, s.y);
            for &i in &items {
                self.set(p_item_at, &[ids[ITEM][i], sid]);
            }
            for &c in &containers {
                self.set(p_container_at, &[ids[CONTAINER][c], sid]);
            }
            if items.is_empty() && containers.is_empty() {
                self.set(p_station_empty, &[sid]);
            }
            let mut stack = items.clone();
            stack.sort_by_key(|&i| fields[ITEM].1[i].level);
            if let Some(&bottom) = stack.first() {
                self.set(p_item_on, &[ids[ITEM][bottom], sid]);
            }
            for pair in stack.windows(2) {
                self.set(p_atop, &[ids[ITEM][pair[1]], ids[ITEM][pair[0]]]);
            }
            if let Some(&top) = stack.last() {
                self.set(p_clear, &[ids[ITEM][top]]);
            }
        }
        Ok(())
    }

    /// What each player holds: an item at its position, else a container, else nothing.
    fn players(&mut self) -> Result<(), LoadError> {
        let (load, fields, ids) = (self.load, self.fields, self.ids);
        let p_has_item = load.pred("has_item", "players")?;
        let p_has_container = load.pred("has_container", "players")?;
        let p_nothing = load.pred("nothing", "players")?;
        for (pi, p) in fields[PLAYER].1.iter().enumerate() {
            let pid = ids[PLAYER][pi];
            if let Some(&i) = self.at(ITEM, p.x, p.y).first() {
                self.set(p_has_item, &[pid, ids[ITEM][i]]);
            } else if let Some(&c) = self.at(CONTAINER, p.x, p.y).first() {
                self.set(p_has_container, &[pid, ids[CONTAINER][c]]);
            } else {
                self.set(p_nothing, &[pid]);
            }
        }
        Ok(())
    }
}

/// A goal's variables and literals as the file writes them, before candidates are known.
struct GoalDraft {
    vars: Vec<GoalVar>,
    /// The type of each variable (that of its first use).
    var_types: Vec<TypeIdx>,
    /// (kind, id) pairs in order of use, shadowed ones included, for the per-kind check.
    kind_ids: Vec<(String, i64)>,
    lits: Vec<GoalLit>,
}

/// Resolves the goal of an environment file against the problem's objects.
fn compile_goal(problem: &Problem, file: &str, raw: &[GoalLiteralJson]) -> Result<Goal, LoadError> {
    let mut draft = goal_literals(problem.domain(), file, raw)?;
    if draft.vars.len() > MAX_GOAL_VARS {
        return Err(LoadError::Invalid {
            file: file.to_owned(),
            used_in: "goal".to_owned(),
            message: format!(
                "{} goal ids; at most {MAX_GOAL_VARS} are supported",
                draft.vars.len()
            ),
        });
    }
    // Candidates per kind, computed once from the initial objects.
    let initial = problem.initial_state();
    bind_candidates(problem, &initial, file, &mut draft)?;
    check_kind_counts(problem, &initial, file, raw, &draft.kind_ids)?;
    Ok(Goal::new(draft.vars, draft.lits))
}

/// The goal literals with their variables, one per goal id, typed by first use.
fn goal_literals(
    domain: &Domain,
    file: &str,
    raw: &[GoalLiteralJson],
) -> Result<GoalDraft, LoadError> {
    let mut vars: Vec<GoalVar> = Vec::new();
    let mut kind_ids: Vec<(String, i64)> = Vec::new();
    let mut var_types = Vec::new();
    let mut lits = Vec::new();
    for (gi, g) in raw.iter().enumerate() {
        let where_ = format!("goal[{gi}]");
        let pred =
            *domain
                .pred_by_name
                .get(&g.predicate)
                .ok_or_else(|| LoadError::UnknownPredicate {
                    file: file.to_owned(),
                    name: g.predicate.clone(),
                    used_in: where_.clone(),
                })?;
        let pdef = &domain.predicates[pred as usize];
        if g.args.len() != pdef.params.len() || g.ids.len() != pdef.params.len() {
            return Err(LoadError::Invalid {
                file: file.to_owned(),
                used_in: where_,
                message: format!(
                    "`{}` takes {} arguments; got {} args and {} ids",
                    g.predicate,
                    pdef.params.len(),
                    g.args.len(),
                    g.ids.len()
                ),
            });
        }
        let mut lit_vars = Vec::new();
        for (slot, (kind, &id)) in g.args.iter().zip(&g.ids).enumerate() {
            if !kind_ids.iter().any(|(k, i)| k == kind && *i == id) {
                kind_ids.push((kind.clone(), id));
            }
            let v = match vars.iter().position(|v| v.id == id) {
                Some(v) => v,
                None => {
                    vars.push(GoalVar {
                        id,
                        kind: kind.clone(),
                        candidates: Vec::new(),
                        group: 0,
                    });
                    var_types.push(pdef.params[slot]);
                    vars.len() - 1
                }
            };
            if var_types[v] != pdef.params[slot] {
                return Err(LoadError::Invalid {
                    file: file.to_owned(),
                    used_in: where_,
                    message: format!(
                        "goal id {id} is used as a {} and as a {}",
                        domain.types[var_types[v] as usize],
                        domain.types[pdef.params[slot] as usize]
                    ),
                });
            }
            lit_vars.push(v);
        }
        lits.push(GoalLit {
            pred,
            vars: lit_vars,
        });
    }
    Ok(GoalDraft {
        vars,
        var_types,
        kind_ids,
        lits,
    })
}

/// Gives each variable its candidates (the initial objects whose names contain its kind,
/// else the fabricated names of objects created later) and its kind group.
fn bind_candidates(
    problem: &Problem,
    initial: &State,
    file: &str,
    draft: &mut GoalDraft,
) -> Result<(), LoadError> {
    let candidates_of = |kind: &str, ty: u8, n_ids: usize| -> Vec<ObjId> {
        let found: Vec<ObjId> = problem
            .objects_of_type(initial, ty)
            .filter(|&o| problem.object_name(o).contains(kind))
            .collect();
        if !found.is_empty() {
            return found;
        }
        // Fabricated names `kind1..kindN` refer to objects created later.
        (1..=n_ids)
            .filter_map(|i| problem.object_by_name(&format!("{kind}{i}")))
            .collect()
    };
    let GoalDraft {
        vars,
        var_types,
        kind_ids,
        ..
    } = draft;
    let mut kinds: Vec<String> = Vec::new();
    for (v, var) in vars.clone().iter().enumerate() {
        let group = match kinds.iter().position(|k| *k == var.kind) {
            Some(g) => g,
            None => {
                kinds.push(var.kind.clone());
                kinds.len() - 1
            }
        };
        let n_ids = kind_ids.iter().filter(|(k, _)| *k == var.kind).count();
        vars[v].candidates = candidates_of(&var.kind, var_types[v], n_ids);
        vars[v].group = group;
        if vars[v].candidates.is_empty() {
            return Err(LoadError::UnsatisfiableGoal {
                file: file.to_owned(),
                reason: format!(
                    "no object can ever be a `{}` (goal id {}): none exists and none can be created",
                    var.kind, var.id
                ),
            });
        }
    }
    Ok(())
}

/// Every kind, shadowed uses included, needs as many candidates as it has ids, or
/// Robotouille's expansion is empty.
fn check_kind_counts(
    problem: &Problem,
    initial: &State,
    file: &str,
    raw: &[GoalLiteralJson],
    kind_ids: &[(String, i64)],
) -> Result<(), LoadError> {
    let domain = problem.domain();
    for (kind, _) in kind_ids {
        let n_ids = kind_ids.iter().filter(|(k, _)| k == kind).count();
        let ty = raw
            .iter()
            .find_map(|g| {
                g.args.iter().position(|a| a == kind).map(|slot| {
                    domain.predicates[domain.pred_by_name[&g.predicate] as usize].params[slot]
                })
            })
            .unwrap_or(0);
        let found = problem
            .objects_of_type(initial, ty)
            .filter(|&o| problem.object_name(o).contains(kind.as_str()))
            .count();
        if found > 0 && found < n_ids {
            return Err(LoadError::UnsatisfiableGoal {
                file: file.to_owned(),
                reason: format!(
                    "the goal needs {n_ids} different `{kind}` objects but there are only {found}"
                ),
            });
        }
    }
    Ok(())
}
