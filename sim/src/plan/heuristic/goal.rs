//! What the goal asks of the kitchen, read once per problem: the item roles, the station
//! variables they refer to, the kind groups bound injectively, the candidates, and the
//! atom bits the per-state reading looks up.

use crate::domain::TypeIdx;
use crate::kitchen::KitchenPreds;
use crate::problem::{Goal, ObjId, Problem};

/// What the goal asks of one item variable.
#[derive(Debug, Clone, Default)]
pub(super) struct ItemRole {
    pub var: usize,
    /// `item_on(v, S)`: the stations S may be.
    pub on: Option<usize>,
    /// `atop(v, w)`: the variables w.
    pub atop: Vec<usize>,
    /// `item_at(v, S)`.
    pub at: Vec<usize>,
    /// The station variable of `item_on` / `item_at` (one per role in Robotouille goals).
    pub station_var: Option<usize>,
    /// `addedto(v, m)`.
    pub added: Option<usize>,
    pub cut: bool,
    pub cooked: bool,
    pub fried: bool,
    /// `clear(v)`: the top of its stack.
    pub top: bool,
}

/// The goal as the heuristic reads it; the estimate's steps are its methods.
#[derive(Debug)]
pub(super) struct KitchenGoal {
    pub roles: Vec<ItemRole>,
    /// Goal literals about containers and meals: (pred, vars).
    pub other: Vec<(u16, Vec<usize>)>,
    /// Candidates per goal variable.
    pub cands: Vec<Vec<ObjId>>,
    pub items: Vec<ObjId>,
    pub stations: Vec<ObjId>,
    /// Station variables that item roles refer to.
    pub station_vars: Vec<usize>,
    /// Role indices per goal-variable kind group (bound injectively).
    pub role_groups: Vec<Vec<usize>>,
    /// Per group, the positions in `station_vars` its roles refer to (its assignment
    /// depends on the station binding only through these).
    pub group_svs: Vec<Vec<usize>>,
    pub item_ty: u8,
    /// Per role, the position of its station variable in `station_vars`.
    pub role_sv: Vec<Option<usize>>,
    /// Per station variable (as in `station_vars`), the roles referring to it.
    pub sv_roles: Vec<Vec<usize>>,
    /// Atom bits of `item_at(i, s)` and `item_on(i, s)`, row `i` of `items`, column `s`
    /// of `stations`; of `atop(i, j)`, row `i` and column `j` of `items`.
    pub item_at_bit: Vec<usize>,
    pub item_on_bit: Vec<usize>,
    pub atop_bit: Vec<usize>,
    pub container_ty: Option<TypeIdx>,
}

impl KitchenGoal {
    /// Reads `problem`'s goal; without the kitchen predicates (`preds` is `None`) it has
    /// no roles and reads no bits.
    pub fn new(problem: &Problem, preds: Option<KitchenPreds>) -> Self {
        let d = problem.domain();
        let goal = &problem.goal;
        let item_ty = d.type_index("item").unwrap_or(u8::MAX);
        let (mut roles, other) = match preds {
            Some(pr) => item_roles(problem, goal, pr, item_ty),
            None => (Vec::new(), Vec::new()),
        };
        let mut station_vars = Vec::new();
        for r in &mut roles {
            r.station_var = r.on.or_else(|| r.at.first().copied());
            if let Some(sv) = r.station_var
                && !station_vars.contains(&sv)
            {
                station_vars.push(sv);
            }
        }
        let role_groups = role_groups(goal, &roles);
        let group_svs = group_station_vars(&roles, &role_groups, &station_vars);
        let role_sv: Vec<Option<usize>> = roles
            .iter()
            .map(|r| {
                r.station_var
                    .and_then(|sv| station_vars.iter().position(|&x| x == sv))
            })
            .collect();
        let sv_roles = station_vars
            .iter()
            .map(|&sv| {
                (0..roles.len())
                    .filter(|&ri| roles[ri].station_var == Some(sv))
                    .collect()
            })
            .collect();
        let init = problem.initial_state();
        let station_ty = d.type_index("station").unwrap_or(u8::MAX);
        let items: Vec<ObjId> = problem.objects_of_type(&init, item_ty).collect();
        let stations: Vec<ObjId> = problem.objects_of_type(&init, station_ty).collect();
        let (item_at_bit, item_on_bit, atop_bit) = match preds {
            Some(pr) => atom_bits(problem, pr, &items, &stations),
            None => (Vec::new(), Vec::new(), Vec::new()),
        };
        Self {
            role_sv,
            sv_roles,
            item_at_bit,
            item_on_bit,
            atop_bit,
            container_ty: d.type_index("container"),
            group_svs,
            roles,
            other,
            cands: goal.vars.iter().map(|v| v.candidates.clone()).collect(),
            items,
            stations,
            role_groups,
            station_vars,
            item_ty,
        }
    }
}

/// A role per item variable, with what the goal's literals ask of it, and the literals
/// about containers and meals.
fn item_roles(
    problem: &Problem,
    goal: &Goal,
    pr: KitchenPreds,
    item_ty: u8,
) -> (Vec<ItemRole>, Vec<(u16, Vec<usize>)>) {
    let mut roles: Vec<ItemRole> = Vec::new();
    let mut other = Vec::new();
    for (v, var) in goal.vars.iter().enumerate() {
        let is_item = var
            .candidates
            .first()
            .is_some_and(|&o| problem.objects[o as usize].ty == item_ty);
        if is_item {
            roles.push(ItemRole {
                var: v,
                ..Default::default()
            });
        }
    }
    for lit in &goal.lits {
        let role = roles.iter_mut().find(|r| r.var == lit.vars[0]);
        match role {
            Some(r) if lit.pred == pr.item_on => r.on = Some(lit.vars[1]),
            Some(r) if lit.pred == pr.atop => r.atop.push(lit.vars[1]),
            Some(r) if lit.pred == pr.item_at => r.at.push(lit.vars[1]),
            Some(r) if lit.pred == pr.addedto => r.added = Some(lit.vars[1]),
            Some(r) if lit.pred == pr.iscut => r.cut = true,
            Some(r) if lit.pred == pr.iscooked => r.cooked = true,
            Some(r) if lit.pred == pr.isfried => r.fried = true,
            Some(r) if lit.pred == pr.clear => r.top = true,
            Some(_) => {}
            None => other.push((lit.pred, lit.vars.clone())),
        }
    }
    (roles, other)
}

/// Role indices per kind group of their variables, groups in order of first use.
fn role_groups(goal: &Goal, roles: &[ItemRole]) -> Vec<Vec<usize>> {
    let mut g: Vec<(usize, Vec<usize>)> = Vec::new();
    for (ri, r) in roles.iter().enumerate() {
        let group = goal.vars[r.var].group;
        match g.iter_mut().find(|(k, _)| *k == group) {
            Some((_, v)) => v.push(ri),
            None => g.push((group, vec![ri])),
        }
    }
    g.into_iter().map(|(_, v)| v).collect()
}

/// Per role group, the positions in `station_vars` of the variables its roles refer to.
fn group_station_vars(
    roles: &[ItemRole],
    role_groups: &[Vec<usize>],
    station_vars: &[usize],
) -> Vec<Vec<usize>> {
    role_groups
        .iter()
        .map(|g| {
            let mut v: Vec<usize> = Vec::new();
            for &ri in g {
                if let Some(k) = roles[ri]
                    .station_var
                    .and_then(|sv| station_vars.iter().position(|&x| x == sv))
                    && !v.contains(&k)
                {
                    v.push(k);
                }
            }
            v
        })
        .collect()
}

/// The bits of `item_at` and `item_on` per (item, station) and of `atop` per (item, item),
/// row by row (see [`KitchenGoal::item_at_bit`]).
fn atom_bits(
    problem: &Problem,
    pr: KitchenPreds,
    items: &[ObjId],
    stations: &[ObjId],
) -> (Vec<usize>, Vec<usize>, Vec<usize>) {
    let (mut item_at_bit, mut item_on_bit, mut atop_bit) = (Vec::new(), Vec::new(), Vec::new());
    for &i in items {
        for &s in stations {
            item_at_bit.push(problem.atom(pr.item_at, &[i, s]));
            item_on_bit.push(problem.atom(pr.item_on, &[i, s]));
        }
        for &j in items {
            atop_bit.push(problem.atom(pr.atop, &[i, j]));
        }
    }
    (item_at_bit, item_on_bit, atop_bit)
}
