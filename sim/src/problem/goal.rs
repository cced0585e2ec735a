//! The goal: variables with candidate objects, bound injectively per kind, and the
//! literals over them. Robotouille expands this into a disjunction of conjunctions; a
//! backtracking search over the variables is equivalent and much faster. The goal reads
//! a state only through the truth of ground predicates, so it needs nothing of the
//! problem; the loader (`load`) resolves the file's goal against the problem's objects.

use super::state::ObjId;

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

    /// A goal over `vars` and `lits` (variables of `lits` index `vars`).
    pub(crate) fn new(vars: Vec<GoalVar>, lits: Vec<GoalLit>) -> Self {
        // Check each literal as soon as its last variable (in id order of first use) is bound.
        let mut check_after = vec![Vec::new(); vars.len() + 1];
        for (li, l) in lits.iter().enumerate() {
            match l.vars.iter().max() {
                Some(&k) => check_after[k].push(li),
                None => check_after[vars.len()].push(li),
            }
        }
        Self {
            vars,
            lits,
            check_after,
        }
    }

    /// Whether goal literal `li` holds under `bind`; `truth` tells whether a ground
    /// predicate is true.
    fn lit_true(&self, truth: &impl Fn(u16, &[ObjId]) -> bool, li: usize, bind: &[ObjId]) -> bool {
        let l = &self.lits[li];
        let mut args = [0 as ObjId; 3];
        for (i, &v) in l.vars.iter().enumerate() {
            args[i] = bind[v];
        }
        let args = &args[..l.vars.len()];
        if (0..args.len()).any(|i| (i + 1..args.len()).any(|j| args[i] == args[j])) {
            return false;
        }
        truth(l.pred, args)
    }

    /// Whether some binding makes every literal true; `truth` tells whether a ground
    /// predicate is true.
    pub(crate) fn holds(&self, truth: impl Fn(u16, &[ObjId]) -> bool) -> bool {
        if self.vars.is_empty() {
            return self.check_after[0]
                .iter()
                .all(|&li| self.lit_true(&truth, li, &[]));
        }
        // A fixed array: the goal test runs inside `step`, which must not allocate.
        let mut bind = [ObjId::MAX; MAX_GOAL_VARS];
        self.search(&truth, 0, &mut bind[..self.vars.len()])
    }

    fn search(&self, truth: &impl Fn(u16, &[ObjId]) -> bool, k: usize, bind: &mut [ObjId]) -> bool {
        if k == self.vars.len() {
            return self.check_after[k]
                .iter()
                .all(|&li| self.lit_true(truth, li, bind));
        }
        let var = &self.vars[k];
        for &c in &var.candidates {
            if (0..k).any(|j| self.vars[j].group == var.group && bind[j] == c) {
                continue;
            }
            bind[k] = c;
            if self.check_after[k]
                .iter()
                .all(|&li| self.lit_true(truth, li, bind))
                && self.search(truth, k + 1, bind)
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
