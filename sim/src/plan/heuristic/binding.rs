//! The cheapest binding: the station variables bound to stations (branch and bound over
//! the choices that can make a difference) and, under each binding, the roles of each
//! kind group assigned injectively to objects; and the timing chain over the assignments.

use super::goal::KitchenGoal;
use super::stacks::{RoleOption, Scene};
use crate::problem::ObjId;

/// What binding a station variable to one station implies for the roles on it.
#[derive(Debug, Clone, Default)]
pub(super) struct StationFacts {
    station: ObjId,
    /// The item directly on the station may be the stack's bottom (or no bottom is asked).
    well_founded: bool,
    /// Some role on this station still has to bring an item there.
    needs_arrival: bool,
    /// Items at the station that sit above an item which has to leave.
    blocked: Vec<ObjId>,
}

/// A role's option with its cost for one binding of the role's station variable.
#[derive(Debug, Clone, Copy)]
pub(super) struct Cand {
    obj: ObjId,
    cost: u32,
}

/// Buffers of the binding search (reused between estimates, each overwritten).
#[derive(Debug, Default)]
pub(super) struct BindingBufs {
    sv_choices: Vec<Vec<ObjId>>,
    facts: Vec<Vec<StationFacts>>,
    rows: Vec<Cand>,
    row_at: Vec<(usize, usize)>,
    /// Per role group, per binding of its station variables: its least cost once computed.
    memo: Vec<Vec<Option<u32>>>,
    choice_lb: Vec<Vec<(u32, usize)>>,
    binding: Vec<usize>,
    /// Objects in use by the assignment being built.
    taken: Vec<bool>,
}

/// What the binding search reads.
struct Tables<'a> {
    facts: &'a [Vec<StationFacts>],
    /// Per role, one row of [`Cand`]s per choice of its station variable (one row when
    /// it has none), the rows of a role next to each other.
    rows: &'a [Cand],
    /// Per role: its first row's start and the row length.
    row_at: &'a [(usize, usize)],
    /// Per station variable, (bound, choice) in increasing order, where the bound sums
    /// the cheapest option under that choice of each role referring to the variable.
    choice_lb: &'a [Vec<(u32, usize)>],
}

impl KitchenGoal {
    /// The least sum of the roles' costs over the bindings of the station variables and
    /// the injective assignments of roles to objects, and the least timing chain over the
    /// assignments; `None` when no binding or assignment exists.
    pub fn least_binding(
        &self,
        sc: &Scene<'_>,
        opts: &[Vec<RoleOption>],
        bufs: &mut BindingBufs,
    ) -> Option<(u32, u32)> {
        let BindingBufs {
            sv_choices,
            facts,
            rows,
            row_at,
            memo,
            choice_lb,
            binding,
            taken,
        } = bufs;
        self.station_choices(opts, sv_choices);
        self.station_facts(sc, opts, sv_choices, facts);
        let facts = &*facts;
        self.cost_rows(opts, facts, rows, row_at);
        // One memo slot per binding of a group's station variables (mixed radix), for the
        // groups that do not depend on every station variable.
        memo.resize_with(self.role_groups.len(), Vec::new);
        for (m, svs) in memo.iter_mut().zip(&self.group_svs) {
            m.clear();
            if svs.len() < self.station_vars.len() {
                m.resize(svs.iter().map(|&k| facts[k].len()).product(), None);
            }
        }
        binding.clear();
        binding.resize(self.station_vars.len(), usize::MAX);
        taken.clear();
        taken.resize(sc.problem.objects.len(), false);
        let chain_max = self.least_chain(opts, taken)?;
        let lb = self.binding_bound(facts, rows, row_at, choice_lb)?;
        let tables = Tables {
            facts,
            rows,
            row_at,
            choice_lb,
        };
        let mut best_total = u32::MAX;
        self.search_stations(&tables, 0, lb, binding, memo, taken, &mut best_total);
        (best_total != u32::MAX).then_some((best_total, chain_max))
    }

    /// The choices of each station variable: only stations where some candidate already
    /// sits can make a difference; every other station is one representative
    /// `ObjId::MAX`.
    fn station_choices(&self, opts: &[Vec<RoleOption>], sv_choices: &mut Vec<Vec<ObjId>>) {
        sv_choices.resize_with(self.station_vars.len(), Vec::new);
        for ((&sv, on_roles), c) in self
            .station_vars
            .iter()
            .zip(&self.sv_roles)
            .zip(sv_choices.iter_mut())
        {
            c.clear();
            for &ri in on_roles {
                for o in &opts[ri] {
                    if o.station != ObjId::MAX
                        && self.cands[sv].contains(&o.station)
                        && !c.contains(&o.station)
                    {
                        c.push(o.station);
                    }
                }
            }
            if self.cands[sv].len() > c.len() {
                c.push(ObjId::MAX);
            }
        }
    }

    /// What each possible binding of each station variable implies.
    fn station_facts(
        &self,
        sc: &Scene<'_>,
        opts: &[Vec<RoleOption>],
        sv_choices: &[Vec<ObjId>],
        facts: &mut Vec<Vec<StationFacts>>,
    ) {
        let (station_of, below, bottom_on) = (sc.station_of, sc.below, sc.bottom_on);
        facts.resize_with(self.station_vars.len(), Vec::new);
        for (((&sv, on_roles), choices), per) in self
            .station_vars
            .iter()
            .zip(&self.sv_roles)
            .zip(sv_choices.iter())
            .zip(facts.iter_mut())
        {
            per.resize_with(choices.len(), Default::default);
            for (f, &t) in per.iter_mut().zip(choices) {
                f.station = t;
                f.well_founded = true;
                f.needs_arrival = false;
                f.blocked.clear();
                if t == ObjId::MAX {
                    continue;
                }
                let bottom = self
                    .items
                    .iter()
                    .copied()
                    .find(|&i| bottom_on[i as usize] == t);
                if let Some(bi) = on_roles.iter().find(|&&ri| self.roles[ri].on == Some(sv)) {
                    f.well_founded = bottom.is_none_or(|b| opts[*bi].iter().any(|o| o.obj == b));
                }
                // An item must leave t when every binding uses it (its kind has no
                // spare candidates) and no role can leave it at t as it is.
                let settled = |x: ObjId| {
                    let must_be_used = self.role_groups.iter().any(|g| {
                        opts[g[0]].iter().any(|o| o.obj == x) && opts[g[0]].len() <= g.len()
                    });
                    if !must_be_used {
                        return true;
                    }
                    on_roles.iter().any(|&ri| {
                        opts[ri]
                            .iter()
                            .any(|o| o.obj == x && o.station == t && o.at == 0)
                    })
                };
                for &i in &self.items {
                    if station_of[i as usize] != t {
                        continue;
                    }
                    let mut x = below[i as usize];
                    while x != ObjId::MAX {
                        if !settled(x) {
                            f.blocked.push(i);
                            break;
                        }
                        x = below[x as usize];
                    }
                }
                f.needs_arrival = on_roles.iter().any(|&ri| {
                    !self.roles[ri].top && !opts[ri].iter().any(|o| o.station == t && o.at == 0)
                });
            }
        }
    }

    /// The rows the binding search reads: per role and choice of its station variable,
    /// each option's cost with the station literal already decided, cheapest first.
    fn cost_rows(
        &self,
        opts: &[Vec<RoleOption>],
        facts: &[Vec<StationFacts>],
        rows: &mut Vec<Cand>,
        row_at: &mut Vec<(usize, usize)>,
    ) {
        rows.clear();
        row_at.clear();
        for ((role, o), sv) in self.roles.iter().zip(opts).zip(&self.role_sv) {
            row_at.push((rows.len(), o.len()));
            let Some(k) = *sv else {
                rows.extend(o.iter().map(|o| Cand {
                    obj: o.obj,
                    cost: o.at,
                }));
                continue;
            };
            for f in &facts[k] {
                rows.extend(o.iter().map(|o| {
                    let at_target = f.station != ObjId::MAX
                        && o.station == f.station
                        && (f.well_founded || role.on.is_some())
                        && !(role.top && f.needs_arrival)
                        && !f.blocked.contains(&o.obj);
                    Cand {
                        obj: o.obj,
                        cost: if at_target { o.at } else { o.away },
                    }
                }));
            }
        }
        // Cheapest first, for the assignment search's pruning.
        for (ri, &(start, len)) in row_at.iter().enumerate() {
            let n_rows = self.role_sv[ri].map_or(1, |k| facts[k].len());
            for r in rows[start..start + n_rows * len].chunks_mut(len) {
                r.sort_unstable_by_key(|c| c.cost);
            }
        }
    }

    /// The timing chain: the least over bindings of the largest over groups, where a
    /// group's least chain does not depend on the binding. `None` when a group has no
    /// assignment under any binding.
    fn least_chain(&self, opts: &[Vec<RoleOption>], taken: &mut [bool]) -> Option<u32> {
        let mut chain_max = 0;
        for group in &self.role_groups {
            let mut g_chain = u32::MAX;
            self.group_chain(opts, group, taken, 0, &mut g_chain);
            if g_chain == u32::MAX {
                return None;
            }
            chain_max = chain_max.max(g_chain);
        }
        Some(chain_max)
    }

    /// The binding search's bound: each role's cheapest option under the choice of its
    /// station variable (roles without one add a constant); fills `choice_lb`. `None` for
    /// a station variable without candidates.
    fn binding_bound(
        &self,
        facts: &[Vec<StationFacts>],
        rows: &[Cand],
        row_at: &[(usize, usize)],
        choice_lb: &mut Vec<Vec<(u32, usize)>>,
    ) -> Option<u32> {
        let row_min = |ri: usize, ci: usize| {
            let (start, len) = row_at[ri];
            rows[start + ci * len].cost
        };
        let mut lb = 0;
        for (ri, sv) in self.role_sv.iter().enumerate() {
            if sv.is_none() {
                lb += row_min(ri, 0);
            }
        }
        choice_lb.resize_with(self.station_vars.len(), Vec::new);
        for ((c, on_roles), per) in choice_lb.iter_mut().zip(&self.sv_roles).zip(facts) {
            c.clear();
            c.extend(
                (0..per.len()).map(|ci| (on_roles.iter().map(|&ri| row_min(ri, ci)).sum(), ci)),
            );
            c.sort_unstable();
            let &(least, _) = c.first()?;
            lb += least;
        }
        Some(lb)
    }

    /// Branch and bound over the bindings of the station variables from `k` on for the
    /// least sum of the groups' cheapest assignments. `lb` is the bound of the binding so
    /// far: every role's cheapest option summed, for the unbound variables the least
    /// over their choices (`best` stays `u32::MAX` when there is no binding).
    #[allow(clippy::too_many_arguments)]
    fn search_stations(
        &self,
        t: &Tables<'_>,
        k: usize,
        lb: u32,
        binding: &mut [usize],
        memo: &mut [Vec<Option<u32>>],
        taken: &mut [bool],
        best: &mut u32,
    ) {
        if k == t.facts.len() {
            // The exact cost is the bound plus what injectivity adds, group by group.
            let mut sum = lb;
            for (gi, group) in self.role_groups.iter().enumerate() {
                let svs = &self.group_svs[gi];
                let excess = if svs.len() == binding.len() {
                    // Depends on the whole binding: no other leaf can reuse it.
                    self.group_excess(t, group, binding, taken)
                } else {
                    // Depends only on the binding of its own station variables: compute
                    // it once per such binding.
                    let key = svs
                        .iter()
                        .fold(0, |acc, &sv| acc * t.facts[sv].len() + binding[sv]);
                    *memo[gi][key]
                        .get_or_insert_with(|| self.group_excess(t, group, binding, taken))
                };
                sum += excess;
                if sum >= *best {
                    return;
                }
            }
            *best = sum;
            return;
        }
        // Without the least choice of this variable, the bound of the rest.
        let lb = lb - t.choice_lb[k][0].0;
        for &(c_lb, ci) in &t.choice_lb[k] {
            if lb + c_lb >= *best {
                break; // the choices are in increasing order of their bounds
            }
            let station = t.facts[k][ci].station;
            if station != ObjId::MAX && (0..k).any(|j| t.facts[j][binding[j]].station == station) {
                continue;
            }
            binding[k] = ci;
            self.search_stations(t, k + 1, lb + c_lb, binding, memo, taken, best);
        }
        binding[k] = usize::MAX;
    }

    /// The role's options with their costs under `binding`, cheapest first.
    fn row<'t>(&self, t: &Tables<'t>, ri: usize, binding: &[usize]) -> &'t [Cand] {
        let (start, len) = t.row_at[ri];
        let start = start + self.role_sv[ri].map_or(0, |sv| binding[sv] * len);
        &t.rows[start..start + len]
    }

    /// What injectivity adds to the group's cost under `binding`: the cheapest injective
    /// assignment of its roles to objects (one exists, see `group_chain`) less the sum of
    /// every role's cheapest option.
    fn group_excess(
        &self,
        t: &Tables<'_>,
        group: &[usize],
        binding: &[usize],
        taken: &mut [bool],
    ) -> u32 {
        // Nothing when the cheapest options are different objects.
        let mut lb = 0;
        let mut distinct = true;
        for &ri in group {
            let c = self.row(t, ri, binding)[0];
            lb += c.cost;
            distinct &= !std::mem::replace(&mut taken[c.obj as usize], true);
        }
        for &ri in group {
            taken[self.row(t, ri, binding)[0].obj as usize] = false;
        }
        if distinct {
            return 0;
        }
        let mut best = u32::MAX;
        self.assign_sum(t, group, binding, taken, 0, lb, &mut best);
        best - lb
    }

    /// Branch and bound over the roles of `group` in order; `rest` sums the cheapest
    /// options of these roles.
    #[allow(clippy::too_many_arguments)]
    fn assign_sum(
        &self,
        t: &Tables<'_>,
        group: &[usize],
        binding: &[usize],
        taken: &mut [bool],
        sum: u32,
        rest: u32,
        best: &mut u32,
    ) {
        let Some((&ri, group)) = group.split_first() else {
            *best = (*best).min(sum);
            return;
        };
        let row = self.row(t, ri, binding);
        let rest = rest - row[0].cost;
        for c in row {
            if sum + c.cost + rest >= *best {
                break; // the rest of the row costs no less
            }
            if taken[c.obj as usize] {
                continue;
            }
            taken[c.obj as usize] = true;
            self.assign_sum(t, group, binding, taken, sum + c.cost, rest, best);
            taken[c.obj as usize] = false;
        }
    }

    /// The smallest timing chain over the injective assignments of the group's roles to
    /// objects (`u32::MAX` when there is none). Unlike the cost it does not depend on the
    /// station binding.
    fn group_chain(
        &self,
        opts: &[Vec<RoleOption>],
        group: &[usize],
        taken: &mut [bool],
        chain: u32,
        best: &mut u32,
    ) {
        let Some((&ri, rest)) = group.split_first() else {
            *best = (*best).min(chain);
            return;
        };
        for o in &opts[ri] {
            let c = chain.max(o.chain);
            if c >= *best || taken[o.obj as usize] {
                continue;
            }
            taken[o.obj as usize] = true;
            self.group_chain(opts, rest, taken, c, best);
            taken[o.obj as usize] = false;
        }
    }
}
