//! Serde mirrors of Robotouille's domain and environment JSON, and the loader that turns a
//! parse failure into an error naming the file, line, column and field.

use std::collections::BTreeMap;

use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::error::LoadError;

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct DomainJson {
    #[serde(default)]
    pub name: String,
    pub object_types: Vec<String>,
    pub predicate_defs: Vec<PredicateDefJson>,
    pub action_defs: Vec<ActionDefJson>,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct PredicateDefJson {
    pub name: String,
    pub param_types: Vec<String>,
    pub language_descriptors: BTreeMap<String, String>,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct LiteralJson {
    pub predicate: String,
    pub params: Vec<String>,
    pub is_true: bool,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct ActionDefJson {
    pub name: String,
    pub precons: Vec<LiteralJson>,
    pub immediate_fx: Vec<LiteralJson>,
    pub sfx: Vec<SfxJson>,
    pub language_description: String,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct SfxJson {
    #[serde(rename = "type")]
    pub kind: String,
    pub param: String,
    #[serde(default)]
    pub fx: Vec<LiteralJson>,
    #[serde(default)]
    pub sfx: Vec<SfxJson>,
    #[serde(default)]
    pub conditions: Vec<LiteralJson>,
    #[serde(default)]
    pub created_obj: Option<CreatedObjJson>,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct CreatedObjJson {
    pub name: String,
    #[serde(rename = "type")]
    pub ty: String,
    pub param: String,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct EnvJson {
    #[serde(default)]
    pub task: Option<String>,
    #[serde(default)]
    pub seed: Option<u64>,
    pub stations: Vec<EntityJson>,
    pub items: Vec<EntityJson>,
    pub players: Vec<PlayerJson>,
    #[serde(default)]
    pub containers: Vec<EntityJson>,
    #[serde(default)]
    pub meals: Vec<EntityJson>,
    pub goal_description: String,
    pub goal: Vec<GoalLiteralJson>,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct EntityJson {
    pub name: String,
    pub x: i64,
    pub y: i64,
    #[serde(rename = "stack-level", default)]
    pub stack_level: i64,
    #[serde(default)]
    pub predicates: Vec<String>,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct PlayerJson {
    pub name: String,
    pub x: i64,
    pub y: i64,
    pub direction: [i64; 2],
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct GoalLiteralJson {
    pub predicate: String,
    pub args: Vec<String>,
    pub ids: Vec<i64>,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct IndexJson {
    pub testing_seeds: Vec<u64>,
    pub instances: Vec<IndexEntryJson>,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct IndexEntryJson {
    pub category: String,
    pub task: String,
    pub seed: u64,
    pub optimal_steps: u32,
    pub max_steps_effective: u32,
}

/// Parses `text` (read from `file`) as `T`. A failure names the file, the line and column
/// where parsing stopped, and the path of the offending field.
pub(crate) fn parse<T: DeserializeOwned>(file: &str, text: &str) -> Result<T, LoadError> {
    let mut de = serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(&mut de).map_err(|err| {
        let field = err.path().to_string();
        let inner = err.into_inner();
        LoadError::Json {
            file: file.to_owned(),
            line: inner.line(),
            column: inner.column(),
            field: if field == "." {
                "<root>".to_owned()
            } else {
                field
            },
            message: inner.to_string(),
        }
    })
}
