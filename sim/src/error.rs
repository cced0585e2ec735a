//! One error enum per operation, so callers can match on what went wrong.

use thiserror::Error;

/// Loading a domain, an environment or an embedded instance failed.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum LoadError {
    #[error("cannot read {file}: {message}")]
    Io { file: String, message: String },
    #[error("{file}:{line}:{column}: field `{field}`: {message}")]
    Json {
        file: String,
        line: usize,
        column: usize,
        field: String,
        message: String,
    },
    #[error("{file}: unknown predicate `{name}` used in {used_in}")]
    UnknownPredicate {
        file: String,
        name: String,
        used_in: String,
    },
    #[error("{file}: unknown object type `{name}` used in {used_in}")]
    UnknownObjectType {
        file: String,
        name: String,
        used_in: String,
    },
    #[error("{file}: unknown special-effect type `{name}` used in {used_in}")]
    UnknownEffectType {
        file: String,
        name: String,
        used_in: String,
    },
    #[error("{file}: {used_in}: {message}")]
    Invalid {
        file: String,
        used_in: String,
        message: String,
    },
    #[error("{file}: the goal can never be satisfied: {reason}")]
    UnsatisfiableGoal { file: String, reason: String },
    #[error("unknown instance `{name}` (try `pace sim list`)")]
    UnknownInstance { name: String },
}

/// Applying an action to a state failed; the state is unchanged.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum StepError {
    /// The action's preconditions do not hold (Robotouille raises an empty `AssertionError`
    /// here before touching anything; no step is consumed).
    #[error("the action '{action}' is not valid in this state")]
    InvalidAction { action: String },
    /// A creation effect would exceed the object slots reserved for created objects.
    #[error("cannot create another `{base}`: all {capacity} reserved slots are in use")]
    CreationCapacity { base: String, capacity: usize },
}

/// Turning an action string into an action failed.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum ParseActionError {
    /// The string names an action of the domain, but it is not valid in this state.
    #[error("The action '{text}' is not valid. Please provide a valid action.")]
    NotValidNow { text: String },
    /// The string does not match any action template of the domain with known objects.
    #[error("The action '{text}' is not valid. Please provide a valid action.")]
    Unknown { text: String },
}

impl ParseActionError {
    /// The feedback Robotouille's agent gives the model for this answer.
    pub fn feedback(&self) -> String {
        self.to_string()
    }
}

/// Parsing an observation text back into a state failed.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum ObservationParseError {
    #[error("observation line {line}: {message}")]
    Line { line: usize, message: String },
    #[error("observation: {0}")]
    Structure(String),
}

/// A planner gave up.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum PlanError {
    #[error("no plan exists: the reachable state space was exhausted after {expanded} states")]
    NoPlan { expanded: u64 },
    #[error(
        "state limit hit: {limit} states stored ({expanded} expanded) without reaching the goal"
    )]
    StateLimit { limit: usize, expanded: u64 },
    #[error("time limit hit after {millis} ms ({expanded} expanded) without reaching the goal")]
    TimeLimit { millis: u64, expanded: u64 },
    #[error("plan would exceed {limit} steps")]
    DepthLimit { limit: u32 },
    #[error(transparent)]
    Step(#[from] StepError),
}
