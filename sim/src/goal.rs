//! The goal: variables with candidate objects, bound injectively per kind, and the
//! literals over them. Robotouille expands this into a disjunction of conjunctions; a
//! backtracking search over the variables is equivalent and much faster.

use crate::error::LoadError;
use crate::json::GoalLiteralJson;
use crate::problem::{ObjId, Problem, State};

/// Most distinct goal ids a goal may use (Robotouille's largest uses 12).
pub const MAX_GOAL_VARS: usize = 64;

#[derive(Debug, Clone)]
pub(crate) struct GoalVar {
    /// The goal id as written in the file.
    pub id: i64,
    /// The kind of the first occurrence of the id (later kinds are shadowed).
    pub kind: String,
    /// Candidate objects; fabricated names map to creation slots.
    pub candidates: Vec<ObjId>,
    /// Index of the kind group: variables in one group bind to different objects.
    pub group: usize,
}

#[derive(Debug, Clone)]
pub(crate) struct GoalLit {
    pub pred: u16,
    pub vars: Vec<usize>,
}

#[derive(Debug, Clone)]
pub(crate) struct Goal {
    pub vars: Vec<GoalVar>,
    pub lits: Vec<GoalLit>,
    /// Literals to check once variable `k` (in binding order) is bound.
    check_after: Vec<Vec<usize>>,
}

impl Goal {
    pub(crate) fn empty() -> Self {
        Self {
            vars: Vec::new(),
            lits: Vec::new(),
            check_after: vec![Vec::new()],
        }
    }

    pub(crate) fn compile(
        problem: &Problem,
        file: &str,
        raw: &[GoalLiteralJson],
    ) -> Result<Self, LoadError> {
        let domain = problem.domain();
        let mut vars: Vec<GoalVar> = Vec::new();
        // (kind, id) pairs in order of use, shadowed ones included, for the per-kind check.
        let mut kind_ids: Vec<(String, i64)> = Vec::new();
        let mut var_types = Vec::new();
        let mut lits = Vec::new();
        for (gi, g) in raw.iter().enumerate() {
            let where_ = format!("goal[{gi}]");
            let pred = *domain.pred_by_name.get(&g.predicate).ok_or_else(|| {
                LoadError::UnknownPredicate {
                    file: file.to_owned(),
                    name: g.predicate.clone(),
                    used_in: where_.clone(),
                }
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

        // Check each literal as soon as its last variable (in id order of first use) is bound.
        let mut check_after = vec![Vec::new(); vars.len() + 1];
        for (li, l) in lits.iter().enumerate() {
            match l.vars.iter().max() {
                Some(&k) => check_after[k].push(li),
                None => check_after[vars.len()].push(li),
            }
        }
        Ok(Self {
            vars,
            lits,
            check_after,
        })
    }

    pub(crate) fn lit_true(
        &self,
        problem: &Problem,
        state: &State,
        li: usize,
        bind: &[ObjId],
    ) -> bool {
        let l = &self.lits[li];
        let mut args = [0 as ObjId; 3];
        for (i, &v) in l.vars.iter().enumerate() {
            args[i] = bind[v];
        }
        let args = &args[..l.vars.len()];
        if (0..args.len()).any(|i| (i + 1..args.len()).any(|j| args[i] == args[j])) {
            return false;
        }
        state.get(problem.atom(l.pred, args))
    }

    pub(crate) fn holds(&self, problem: &Problem, state: &State) -> bool {
        if self.vars.is_empty() {
            return self.check_after[0]
                .iter()
                .all(|&li| self.lit_true(problem, state, li, &[]));
        }
        // A fixed array: the goal test runs inside `step`, which must not allocate.
        let mut bind = [ObjId::MAX; MAX_GOAL_VARS];
        self.search(problem, state, 0, &mut bind[..self.vars.len()])
    }

    fn search(&self, problem: &Problem, state: &State, k: usize, bind: &mut [ObjId]) -> bool {
        if k == self.vars.len() {
            return self.check_after[k]
                .iter()
                .all(|&li| self.lit_true(problem, state, li, bind));
        }
        let var = &self.vars[k];
        for &c in &var.candidates {
            if (0..k).any(|j| self.vars[j].group == var.group && bind[j] == c) {
                continue;
            }
            bind[k] = c;
            if self.check_after[k]
                .iter()
                .all(|&li| self.lit_true(problem, state, li, bind))
                && self.search(problem, state, k + 1, bind)
            {
                return true;
            }
        }
        bind[k] = ObjId::MAX;
        false
    }

    /// Number of conjunctions in Robotouille's expansion (injective per kind, product over
    /// kinds), shadowed kinds ignored.
    pub(crate) fn conjunction_count(&self) -> u128 {
        let groups = self.vars.iter().map(|v| v.group).max().map_or(0, |g| g + 1);
        let mut total: u128 = 1;
        for g in 0..groups {
            let members: Vec<&GoalVar> = self.vars.iter().filter(|v| v.group == g).collect();
            let n = members[0].candidates.len() as u128;
            let k = members.len() as u128;
            let mut perms: u128 = 1;
            for i in 0..k {
                perms *= n.saturating_sub(i);
            }
            total *= perms;
        }
        total
    }
}
