//! Loading a problem from an environment: the object slots, the layout of the ground
//! predicates' bits, the initial state and the goal.

use std::collections::HashMap;
use std::sync::Arc;

use super::goal::{Goal, GoalLit, GoalVar, MAX_GOAL_VARS};
use super::{MAX_OBJECTS, ObjId, ObjectInfo, Problem, State};
use crate::domain::{Domain, MAX_ARITY, TypeIdx};
use crate::error::LoadError;
use crate::json::{EnvJson, GoalLiteralJson};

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
        problem.goal = compile_goal(&problem, file, &env.goal)?;
        Ok(problem)
    }
}

/// Resolves the goal of an environment file against the problem's objects.
fn compile_goal(problem: &Problem, file: &str, raw: &[GoalLiteralJson]) -> Result<Goal, LoadError> {
    let domain = problem.domain();
    let mut vars: Vec<GoalVar> = Vec::new();
    // (kind, id) pairs in order of use, shadowed ones included, for the per-kind check.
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

    if vars.len() > MAX_GOAL_VARS {
        return Err(LoadError::Invalid {
            file: file.to_owned(),
            used_in: "goal".to_owned(),
            message: format!(
                "{} goal ids; at most {MAX_GOAL_VARS} are supported",
                vars.len()
            ),
        });
    }
    // Candidates per kind, computed once from the initial objects.
    let initial = problem.initial_state();
    let candidates_of = |kind: &str, ty: u8, n_ids: usize| -> Vec<ObjId> {
        let found: Vec<ObjId> = problem
            .objects_of_type(&initial, ty)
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
    // Every kind, shadowed uses included, needs as many candidates as it has ids, or
    // Robotouille's expansion is empty.
    for (kind, _) in &kind_ids {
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
            .objects_of_type(&initial, ty)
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

    Ok(Goal::new(vars, lits))
}
