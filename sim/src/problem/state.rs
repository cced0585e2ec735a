//! A problem's states and grounded actions: object slots, the bits of the true ground
//! predicates, the special effects under way. The lowest layer of the problem: it knows
//! nothing of the objects' names or of the domain's actions.

use crate::domain::{BIND_SLOTS, MAX_EFFECT_NODES, MAX_PARAMS};

/// Index of an object slot in a problem. Slots are grouped by type in domain order; each
/// type's initial objects come first, then the slots reserved for objects created later.
pub type ObjId = u16;

pub(crate) const NONE: ObjId = ObjId::MAX;

/// Most objects (initial plus reserved creation slots) a problem may have.
pub const MAX_OBJECTS: usize = 1024;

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
    #[inline]
    pub(super) fn same_effect(&self, other: &ActiveEffect) -> bool {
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

    // The hottest call of every search; the hint keeps it inlined into the other modules'
    // code units where no cross-unit inlining runs (the incremental test profile).
    #[inline]
    pub(crate) fn get(&self, bit: usize) -> bool {
        self.bits[bit / 64] >> (bit % 64) & 1 == 1
    }

    #[inline]
    pub(super) fn set(&mut self, bit: usize, value: bool) {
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
