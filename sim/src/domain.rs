//! The compiled domain: object types, typed predicates, and actions whose parameters,
//! literals and special effects are resolved to indices once at load time.

use std::collections::HashMap;

use crate::error::LoadError;
use crate::json::{ActionDefJson, DomainJson, LiteralJson, SfxJson};

/// Most parameters an action may have (fill-bowl has five).
pub const MAX_PARAMS: usize = 6;
/// Binding slot of the object made by a creation effect (after the action's parameters).
pub(crate) const CREATED_SLOT: usize = MAX_PARAMS;
/// Slots of a bound effect: the action's parameters plus the created object.
pub(crate) const BIND_SLOTS: usize = MAX_PARAMS + 1;
/// Most arguments a predicate may have.
pub(crate) const MAX_ARITY: usize = 3;
/// Most nodes in one special-effect tree (fill-pot: conditional, delayed, creation).
pub(crate) const MAX_EFFECT_NODES: usize = 4;

/// Passive updates after which a delayed effect fires (hard-coded in Robotouille).
pub const DELAYED_GOAL_TIME: u8 = 4;
/// Activations after which a repetitive effect fires (hard-coded in Robotouille).
pub const REPETITIVE_GOAL_REPETITIONS: u8 = 3;

/// Index of an object type in the domain's `object_types` (their order fixes state order).
pub type TypeIdx = u8;

/// The player type: environments list their object types in a fixed order.
pub(crate) const PLAYER_TYPE: TypeIdx = 2;

/// A string with `{k}` placeholders.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Template {
    pub pieces: Vec<Piece>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Piece {
    Text(String),
    /// Index of the placeholder: a predicate argument position or an action parameter.
    Slot(usize),
}

impl Template {
    /// Parses `{name}` placeholders, resolving each name with `resolve`.
    fn parse(text: &str, mut resolve: impl FnMut(&str) -> Option<usize>) -> Result<Self, String> {
        let mut pieces = Vec::new();
        let mut rest = text;
        while let Some(open) = rest.find('{') {
            if open > 0 {
                pieces.push(Piece::Text(rest[..open].to_owned()));
            }
            let close = rest[open..]
                .find('}')
                .ok_or_else(|| format!("unclosed `{{` in template `{text}`"))?
                + open;
            let name = &rest[open + 1..close];
            let slot = resolve(name)
                .ok_or_else(|| format!("unknown placeholder `{{{name}}}` in template `{text}`"))?;
            pieces.push(Piece::Slot(slot));
            rest = &rest[close + 1..];
        }
        if !rest.is_empty() {
            pieces.push(Piece::Text(rest.to_owned()));
        }
        Ok(Self { pieces })
    }

    pub fn render_with<W: core::fmt::Write>(
        &self,
        out: &mut W,
        mut arg: impl FnMut(&mut W, usize),
    ) {
        for piece in &self.pieces {
            match piece {
                Piece::Text(text) => {
                    let _ = out.write_str(text);
                }
                Piece::Slot(slot) => arg(out, *slot),
            }
        }
    }

    /// Matches `text` against the template, returning the text of each slot. Slot texts are
    /// object names, which never contain spaces or apostrophes.
    pub fn match_text<'t>(&self, text: &'t str) -> Option<Vec<(usize, &'t str)>> {
        let mut out = Vec::new();
        let mut rest = text;
        let mut i = 0;
        while i < self.pieces.len() {
            match &self.pieces[i] {
                Piece::Text(lit) => {
                    rest = rest.strip_prefix(lit.as_str())?;
                }
                Piece::Slot(slot) => {
                    let end = match self.pieces.get(i + 1) {
                        Some(Piece::Text(next)) => rest.find(next.as_str())?,
                        Some(Piece::Slot(_)) => return None,
                        None => rest.len(),
                    };
                    let name = &rest[..end];
                    if name.is_empty() || name.contains(char::is_whitespace) {
                        return None;
                    }
                    out.push((*slot, name));
                    rest = &rest[end..];
                }
            }
            i += 1;
        }
        rest.is_empty().then_some(out)
    }
}

#[derive(Debug, Clone)]
pub(crate) struct PredicateDef {
    pub name: String,
    pub params: Vec<TypeIdx>,
    /// Sentence used when the predicate is listed under the object in position `i`; one
    /// per position, so every true fact appears under each of its arguments.
    pub descriptors: Vec<Template>,
}

/// A literal whose arguments are binding slots of an action (or of a bound effect).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Lit {
    pub pred: u16,
    pub arity: u8,
    pub args: [u8; MAX_ARITY],
    pub value: bool,
    /// The literal names one parameter twice: such a ground predicate never exists.
    pub degenerate: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum EffectKind {
    Conditional,
    Delayed,
    Repetitive,
    /// Creates an object of `ty` named after `base` (index into [`Domain::creation_bases`]).
    Creation {
        ty: TypeIdx,
        base: u8,
    },
}

#[derive(Debug, Clone)]
pub(crate) struct EffectNode {
    pub kind: EffectKind,
    /// Slot of the entry's `param` (its `arg`).
    pub param_slot: u8,
    pub conditions: Vec<Lit>,
    pub fx: Vec<Lit>,
    pub children: Vec<u8>,
}

/// One top-level special effect of an action, flattened in pre-order (node 0 is the root).
#[derive(Debug, Clone)]
pub(crate) struct EffectTree {
    pub nodes: Vec<EffectNode>,
    /// Binding slots that occur in the tree's predicates or as an `arg`: two bound effects
    /// are the same effect when they agree on these (Robotouille's effect equality).
    pub identity_slots: Vec<u8>,
    /// The tree has a creation node (at most one).
    pub creates: bool,
}

/// What kind of physical activity an action is, for the actuator's time model.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum ActionCategory {
    /// The robot travels between stations.
    Move,
    /// Pick, place, stack, unstack, add, pour.
    Manipulate,
    /// Cut, cook, fry, boil: the robot works an item at a station.
    Process,
    /// Filling a container with water.
    Fill,
    /// Waiting.
    Noop,
}

/// One step of grounding an action: which parameter it binds, where the candidates come
/// from and which preconditions become checkable (those whose arguments are all bound).
#[derive(Debug, Clone)]
pub(crate) struct ParamPlan {
    pub param: u8,
    pub ty: TypeIdx,
    /// Parameters of the same type bound in earlier steps: a grounding uses distinct
    /// objects.
    pub distinct_from: Vec<u8>,
    /// A true, non-degenerate precondition over `param` and parameters bound earlier, with
    /// the position of `param` in it. Only objects that make it true can be valid, so the
    /// grounder reads the candidates from its bits instead of trying every object.
    pub source: Option<(Lit, u8)>,
    /// The other preconditions that become checkable at this step.
    pub checks: Vec<Lit>,
}

#[derive(Debug, Clone)]
pub(crate) struct ActionDef {
    pub name: String,
    pub param_names: Vec<String>,
    pub param_types: Vec<TypeIdx>,
    pub precons: Vec<Lit>,
    /// How the grounder binds the parameters, in binding order.
    pub ground: Vec<ParamPlan>,
    /// Preconditions without arguments: they hold for every grounding or for none.
    pub nullary: Vec<Lit>,
    pub immediate: Vec<Lit>,
    pub effects: Vec<EffectTree>,
    pub template: Template,
    pub category: ActionCategory,
}

/// A compiled Robotouille domain.
#[derive(Debug, Clone)]
pub struct Domain {
    pub(crate) name: String,
    pub(crate) types: Vec<String>,
    pub(crate) predicates: Vec<PredicateDef>,
    pub(crate) pred_by_name: HashMap<String, u16>,
    pub(crate) actions: Vec<ActionDef>,
    /// Base names of objects that creation effects make (`water`), with their type.
    pub(crate) creation_bases: Vec<(String, TypeIdx)>,
}

impl Domain {
    /// Compiles a domain from its JSON text; `file` names the source in errors.
    pub fn from_json(file: &str, text: &str) -> Result<Self, LoadError> {
        let json: DomainJson = crate::json::parse(file, text)?;
        Compiler { file }.compile(json)
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Object type names in state order.
    pub fn object_types(&self) -> &[String] {
        &self.types
    }

    /// Action names in domain order.
    pub fn action_names(&self) -> impl Iterator<Item = &str> {
        self.actions.iter().map(|a| a.name.as_str())
    }

    pub(crate) fn type_index(&self, name: &str) -> Option<TypeIdx> {
        self.types
            .iter()
            .position(|t| t == name)
            .map(|i| i as TypeIdx)
    }
}

/// Compiles one literal of an action: (literal, where it is, created-object name).
type LitCompiler<'a> = dyn Fn(&LiteralJson, String, Option<&str>) -> Result<Lit, LoadError> + 'a;

struct Compiler<'f> {
    file: &'f str,
}

impl Compiler<'_> {
    fn invalid(&self, used_in: impl Into<String>, message: impl Into<String>) -> LoadError {
        LoadError::Invalid {
            file: self.file.to_owned(),
            used_in: used_in.into(),
            message: message.into(),
        }
    }

    fn compile(&self, json: DomainJson) -> Result<Domain, LoadError> {
        let types = json.object_types.clone();
        if types.len() > u8::MAX as usize {
            return Err(self.invalid("object_types", "too many object types"));
        }
        let (predicates, pred_by_name) = self.compile_predicates(&json, &types)?;
        let param_type = self.param_types(&json, &predicates, &pred_by_name)?;

        let mut creation_bases: Vec<(String, TypeIdx)> = Vec::new();
        let mut actions = Vec::new();
        for (ai, a) in json.action_defs.iter().enumerate() {
            actions.push(self.compile_action(
                ai,
                a,
                &predicates,
                &pred_by_name,
                &param_type,
                &types,
                &mut creation_bases,
            )?);
        }
        if actions.len() > u8::MAX as usize {
            return Err(self.invalid("action_defs", "too many actions"));
        }
        let hoist_players = !creation_bases.iter().any(|&(_, t)| t == PLAYER_TYPE);
        for a in &mut actions {
            (a.ground, a.nullary) = ground_plan(&a.param_types, &a.precons, hoist_players);
        }
        Ok(Domain {
            name: json.name,
            types,
            predicates,
            pred_by_name,
            actions,
            creation_bases,
        })
    }

    /// The predicate definitions, with their argument types and descriptors, and an index
    /// by name.
    fn compile_predicates(
        &self,
        json: &DomainJson,
        types: &[String],
    ) -> Result<(Vec<PredicateDef>, HashMap<String, u16>), LoadError> {
        let type_of = |name: &str, used_in: String| -> Result<TypeIdx, LoadError> {
            types
                .iter()
                .position(|t| t == name)
                .map(|i| i as TypeIdx)
                .ok_or_else(|| LoadError::UnknownObjectType {
                    file: self.file.to_owned(),
                    name: name.to_owned(),
                    used_in,
                })
        };

        let mut predicates = Vec::new();
        let mut pred_by_name = HashMap::new();
        for (pi, p) in json.predicate_defs.iter().enumerate() {
            let where_ = format!("predicate_defs[{pi}] (`{}`)", p.name);
            if p.param_types.len() > MAX_ARITY {
                return Err(self.invalid(where_, format!("more than {MAX_ARITY} parameters")));
            }
            let params = p
                .param_types
                .iter()
                .map(|t| type_of(t, where_.clone()))
                .collect::<Result<Vec<_>, _>>()?;
            let mut descriptors = vec![None; params.len()];
            for (key, text) in &p.language_descriptors {
                let pos: usize = key.parse().map_err(|_| {
                    self.invalid(
                        &where_,
                        format!("language descriptor key `{key}` is not a number"),
                    )
                })?;
                if pos >= params.len() {
                    return Err(
                        self.invalid(&where_, format!("language descriptor `{key}` out of range"))
                    );
                }
                if text.trim() != text || text.is_empty() {
                    return Err(self.invalid(
                        &where_,
                        format!("language descriptor `{key}` (`{text}`) is empty or has leading or trailing whitespace: the observation could not be read back"),
                    ));
                }
                let template = Template::parse(text, |name| {
                    name.parse::<usize>().ok().filter(|i| *i < params.len())
                })
                .map_err(|m| self.invalid(&where_, m))?;
                // The observation text is parsed back into a state: a sentence that drops
                // or repeats an argument could not be read back.
                let mut uses = vec![0usize; params.len()];
                for piece in &template.pieces {
                    if let Piece::Slot(i) = piece {
                        uses[*i] += 1;
                    }
                }
                if let Some(i) = uses.iter().position(|&n| n != 1) {
                    return Err(self.invalid(
                        &where_,
                        format!(
                            "language descriptor `{key}` (`{text}`) must name every parameter once; `{{{i}}}` appears {} times",
                            uses[i]
                        ),
                    ));
                }
                // An argument is read back as the word between the texts around it: text
                // glued to it (`{0}1`) would become part of the object's name.
                let glued = template.pieces.windows(2).any(|w| match w {
                    [Piece::Text(t), Piece::Slot(_)] => !t.ends_with(' '),
                    [Piece::Slot(_), Piece::Text(t)] => !t.starts_with(' '),
                    [Piece::Slot(_), Piece::Slot(_)] => true,
                    _ => false,
                });
                if glued {
                    return Err(self.invalid(
                        &where_,
                        format!("language descriptor `{key}` (`{text}`): every `{{n}}` must stand as a word of its own, with a space or the sentence's start or end on each side"),
                    ));
                }
                descriptors[pos] = Some(template);
            }
            // A true fact is listed under each of its arguments; a position without a
            // sentence would drop the fact from the observation (and Robotouille's own
            // renderer would fail on it).
            let descriptors = descriptors
                .into_iter()
                .enumerate()
                .map(|(pos, d)| {
                    d.ok_or_else(|| {
                        self.invalid(
                            &where_,
                            format!("no language descriptor for argument position {pos} (key `\"{pos}\"`): every position needs a sentence, or a true `{}` fact could not be shown in the observation", p.name),
                        )
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            if pred_by_name.insert(p.name.clone(), pi as u16).is_some() {
                return Err(self.invalid(where_, "predicate defined twice"));
            }
            predicates.push(PredicateDef {
                name: p.name.clone(),
                params,
                descriptors,
            });
        }
        Ok((predicates, pred_by_name))
    }

    /// Parameter names are global to the file: each gets its type from the first
    /// predicate argument slot where it appears.
    fn param_types(
        &self,
        json: &DomainJson,
        predicates: &[PredicateDef],
        pred_by_name: &HashMap<String, u16>,
    ) -> Result<HashMap<String, TypeIdx>, LoadError> {
        let mut param_type: HashMap<String, TypeIdx> = HashMap::new();
        for (ai, a) in json.action_defs.iter().enumerate() {
            let mut visit = |lit: &LiteralJson, where_: String| -> Result<(), LoadError> {
                let pi = *pred_by_name.get(&lit.predicate).ok_or_else(|| {
                    LoadError::UnknownPredicate {
                        file: self.file.to_owned(),
                        name: lit.predicate.clone(),
                        used_in: where_.clone(),
                    }
                })?;
                let pdef: &PredicateDef = &predicates[pi as usize];
                if lit.params.len() != pdef.params.len() {
                    return Err(self.invalid(
                        where_,
                        format!(
                            "`{}` takes {} arguments, got {}",
                            lit.predicate,
                            pdef.params.len(),
                            lit.params.len()
                        ),
                    ));
                }
                for (slot, name) in lit.params.iter().enumerate() {
                    param_type.entry(name.clone()).or_insert(pdef.params[slot]);
                }
                Ok(())
            };
            let base = format!("action_defs[{ai}] (`{}`)", a.name);
            for (i, l) in a.precons.iter().enumerate() {
                visit(l, format!("{base}.precons[{i}]"))?;
            }
            for (i, l) in a.immediate_fx.iter().enumerate() {
                visit(l, format!("{base}.immediate_fx[{i}]"))?;
            }
            fn walk(
                sfx: &[SfxJson],
                path: &str,
                visit: &mut dyn FnMut(&LiteralJson, String) -> Result<(), LoadError>,
            ) -> Result<(), LoadError> {
                for (i, s) in sfx.iter().enumerate() {
                    let p = format!("{path}.sfx[{i}]");
                    for (j, l) in s.conditions.iter().enumerate() {
                        visit(l, format!("{p}.conditions[{j}]"))?;
                    }
                    for (j, l) in s.fx.iter().enumerate() {
                        visit(l, format!("{p}.fx[{j}]"))?;
                    }
                    walk(&s.sfx, &p, visit)?;
                }
                Ok(())
            }
            walk(&a.sfx, &base, &mut visit)?;
        }
        Ok(param_type)
    }

    #[allow(clippy::too_many_arguments)]
    fn compile_action(
        &self,
        ai: usize,
        a: &ActionDefJson,
        predicates: &[PredicateDef],
        pred_by_name: &HashMap<String, u16>,
        param_type: &HashMap<String, TypeIdx>,
        types: &[String],
        creation_bases: &mut Vec<(String, TypeIdx)>,
    ) -> Result<ActionDef, LoadError> {
        let base = format!("action_defs[{ai}] (`{}`)", a.name);
        let (names, types_of_params) = self.action_params(a, &base, param_type)?;

        let lit =
            |l: &LiteralJson, where_: String, created: Option<&str>| -> Result<Lit, LoadError> {
                let pi = pred_by_name[&l.predicate];
                let pdef = &predicates[pi as usize];
                let mut args = [0u8; MAX_ARITY];
                for (slot, pname) in l.params.iter().enumerate() {
                    let idx = if created == Some(pname.as_str()) {
                        CREATED_SLOT
                    } else {
                        names.iter().position(|n| n == pname).ok_or_else(|| {
                            self.invalid(
                                &where_,
                                format!("`{pname}` is not a parameter of the action"),
                            )
                        })?
                    };
                    let ty = if idx == CREATED_SLOT {
                        param_type[pname]
                    } else {
                        types_of_params[idx]
                    };
                    if ty != pdef.params[slot] {
                        return Err(self.invalid(
                            &where_,
                            format!(
                                "`{pname}` is a {} but argument {slot} of `{}` is a {}",
                                types[ty as usize], l.predicate, types[pdef.params[slot] as usize]
                            ),
                        ));
                    }
                    args[slot] = idx as u8;
                }
                let n = l.params.len();
                let degenerate = (0..n).any(|i| (i + 1..n).any(|j| l.params[i] == l.params[j]));
                Ok(Lit {
                    pred: pi,
                    arity: n as u8,
                    args,
                    value: l.is_true,
                    degenerate,
                })
            };

        let precons = a
            .precons
            .iter()
            .enumerate()
            .map(|(i, l)| lit(l, format!("{base}.precons[{i}]"), None))
            .collect::<Result<Vec<_>, _>>()?;
        let immediate = a
            .immediate_fx
            .iter()
            .enumerate()
            .map(|(i, l)| lit(l, format!("{base}.immediate_fx[{i}]"), None))
            .collect::<Result<Vec<_>, _>>()?;

        let effects = a
            .sfx
            .iter()
            .enumerate()
            .map(|(si, s)| {
                self.effect_tree(
                    s,
                    &format!("{base}.sfx[{si}]"),
                    &names,
                    &lit,
                    types,
                    creation_bases,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;

        let text = &a.language_description;
        // An action is read back from its exact text (trimmed): text around it could
        // never match.
        if text.trim() != text || text.is_empty() {
            return Err(self.invalid(
                format!("{base}.language_description"),
                format!("`{text}` is empty or has leading or trailing whitespace: the action's text could not be read back"),
            ));
        }
        let template = Template::parse(text, |n| names.iter().position(|x| x == n))
            .map_err(|m| self.invalid(format!("{base}.language_description"), m))?;

        let category = derive_category(a, &precons, &immediate, &effects, predicates);
        Ok(ActionDef {
            name: a.name.clone(),
            param_names: names.clone(),
            param_types: types_of_params,
            precons,
            // Planned in `compile`, once every creation is known.
            ground: Vec::new(),
            nullary: Vec::new(),
            immediate,
            effects,
            template,
            category,
        })
    }

    /// The action's parameters in order of first appearance (precons, immediate fx,
    /// top-level sfx), with their types.
    fn action_params(
        &self,
        a: &ActionDefJson,
        base: &str,
        param_type: &HashMap<String, TypeIdx>,
    ) -> Result<(Vec<String>, Vec<TypeIdx>), LoadError> {
        let mut names: Vec<String> = Vec::new();
        let mut add = |n: &str| {
            if !names.iter().any(|x| x == n) {
                names.push(n.to_owned());
            }
        };
        for l in a.precons.iter().chain(&a.immediate_fx) {
            for p in &l.params {
                add(p);
            }
        }
        for s in &a.sfx {
            add(&s.param);
        }
        if names.len() > MAX_PARAMS {
            return Err(self.invalid(base, format!("more than {MAX_PARAMS} parameters")));
        }
        let mut types_of_params = Vec::new();
        for n in &names {
            let ty = *param_type.get(n).ok_or_else(|| {
                self.invalid(
                    base,
                    format!("parameter `{n}` never appears in a predicate, so it has no type"),
                )
            })?;
            types_of_params.push(ty);
        }
        Ok((names, types_of_params))
    }

    /// One top-level special effect, flattened, with the slots that identify it.
    fn effect_tree(
        &self,
        s: &SfxJson,
        where_: &str,
        names: &[String],
        lit: &LitCompiler<'_>,
        types: &[String],
        creation_bases: &mut Vec<(String, TypeIdx)>,
    ) -> Result<EffectTree, LoadError> {
        let mut nodes = Vec::new();
        self.flatten(
            s,
            where_,
            None,
            names,
            lit,
            &mut nodes,
            types,
            creation_bases,
        )?;
        if nodes.len() > MAX_EFFECT_NODES {
            return Err(self.invalid(
                where_,
                format!("more than {MAX_EFFECT_NODES} nested special effects"),
            ));
        }
        let creations = nodes
            .iter()
            .filter(|n| matches!(n.kind, EffectKind::Creation { .. }))
            .count();
        if creations > 1 {
            return Err(self.invalid(where_, "more than one creation in one special-effect tree"));
        }
        let mut identity_slots: Vec<u8> = Vec::new();
        for n in &nodes {
            for l in n.conditions.iter().chain(&n.fx) {
                for &a in &l.args[..l.arity as usize] {
                    if a as usize != CREATED_SLOT && !identity_slots.contains(&a) {
                        identity_slots.push(a);
                    }
                }
            }
            if n.param_slot as usize != CREATED_SLOT && !identity_slots.contains(&n.param_slot) {
                identity_slots.push(n.param_slot);
            }
        }
        Ok(EffectTree {
            nodes,
            identity_slots,
            creates: creations == 1,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn flatten(
        &self,
        s: &SfxJson,
        where_: &str,
        created: Option<&str>,
        names: &[String],
        lit: &LitCompiler<'_>,
        nodes: &mut Vec<EffectNode>,
        types: &[String],
        creation_bases: &mut Vec<(String, TypeIdx)>,
    ) -> Result<u8, LoadError> {
        let mut created = created;
        let kind = match s.kind.as_str() {
            "conditional" => EffectKind::Conditional,
            "delayed" => EffectKind::Delayed,
            "repetitive" => EffectKind::Repetitive,
            "creation" => {
                let obj = s
                    .created_obj
                    .as_ref()
                    .ok_or_else(|| self.invalid(where_, "a creation effect needs `created_obj`"))?;
                let ty = types.iter().position(|t| *t == obj.ty).ok_or_else(|| {
                    LoadError::UnknownObjectType {
                        file: self.file.to_owned(),
                        name: obj.ty.clone(),
                        used_in: format!("{where_}.created_obj"),
                    }
                })? as TypeIdx;
                let base = match creation_bases.iter().position(|(n, _)| *n == obj.name) {
                    Some(b) => b,
                    None => {
                        creation_bases.push((obj.name.clone(), ty));
                        creation_bases.len() - 1
                    }
                };
                if creation_bases[base].1 != ty {
                    return Err(
                        self.invalid(where_, format!("`{}` is created with two types", obj.name))
                    );
                }
                created = Some(obj.param.as_str());
                EffectKind::Creation {
                    ty,
                    base: base as u8,
                }
            }
            "deletion" => {
                return Err(self.invalid(
                    where_,
                    "deletion effects are not supported (unused by Robotouille and broken in its Python code)",
                ));
            }
            other => {
                return Err(LoadError::UnknownEffectType {
                    file: self.file.to_owned(),
                    name: other.to_owned(),
                    used_in: where_.to_owned(),
                });
            }
        };
        let param_slot =
            if created == Some(s.param.as_str()) && !matches!(kind, EffectKind::Creation { .. }) {
                CREATED_SLOT
            } else {
                names.iter().position(|n| *n == s.param).ok_or_else(|| {
                    self.invalid(
                        where_,
                        format!("`{}` is not a parameter of the action", s.param),
                    )
                })?
            } as u8;
        let conditions = s
            .conditions
            .iter()
            .enumerate()
            .map(|(i, l)| lit(l, format!("{where_}.conditions[{i}]"), created))
            .collect::<Result<Vec<_>, _>>()?;
        let fx =
            s.fx.iter()
                .enumerate()
                .map(|(i, l)| lit(l, format!("{where_}.fx[{i}]"), created))
                .collect::<Result<Vec<_>, _>>()?;
        let me = nodes.len() as u8;
        nodes.push(EffectNode {
            kind,
            param_slot,
            conditions,
            fx,
            children: Vec::new(),
        });
        for (i, child) in s.sfx.iter().enumerate() {
            let c = self.flatten(
                child,
                &format!("{where_}.sfx[{i}]"),
                created,
                names,
                lit,
                nodes,
                types,
                creation_bases,
            )?;
            nodes[me as usize].children.push(c);
        }
        Ok(me)
    }
}

/// Plans the grounding of an action. Robotouille's order is the Cartesian product over
/// the parameters in order, but a player parameter has one candidate (the player whose
/// turn it is), so binding it first yields the same sequence while making the player's
/// preconditions (`loc`, `has_item`, ...) sources for the other parameters. That holds
/// only when `hoist_players`: no effect creates players. Each precondition is checked at
/// the first step where its arguments are bound, and each step reads its candidates from
/// the most specific true precondition available (most arguments; the first such).
fn ground_plan(
    param_types: &[TypeIdx],
    precons: &[Lit],
    hoist_players: bool,
) -> (Vec<ParamPlan>, Vec<Lit>) {
    let n = param_types.len();
    let hoisted = |k: usize| hoist_players && param_types[k] == PLAYER_TYPE;
    let order: Vec<usize> = (0..n)
        .filter(|&k| hoisted(k))
        .chain((0..n).filter(|&k| !hoisted(k)))
        .collect();
    let mut step_of = [0usize; MAX_PARAMS];
    for (step, &k) in order.iter().enumerate() {
        step_of[k] = step;
    }
    let mut plan: Vec<ParamPlan> = order
        .iter()
        .enumerate()
        .map(|(step, &k)| ParamPlan {
            param: k as u8,
            ty: param_types[k],
            distinct_from: order[..step]
                .iter()
                .filter(|&&j| param_types[j] == param_types[k])
                .map(|&j| j as u8)
                .collect(),
            source: None,
            checks: Vec::new(),
        })
        .collect();
    let mut nullary = Vec::new();
    for l in precons {
        match l.args[..l.arity as usize]
            .iter()
            .map(|&a| step_of[a as usize])
            .max()
        {
            Some(step) => plan[step].checks.push(*l),
            None => nullary.push(*l),
        }
    }
    for p in &mut plan {
        // A non-degenerate literal names `param` once, being checkable only now.
        let best = p
            .checks
            .iter()
            .enumerate()
            .filter(|(_, l)| l.value && !l.degenerate)
            .max_by_key(|&(i, l)| (l.arity, std::cmp::Reverse(i)))
            .map(|(i, _)| i);
        if let Some(i) = best {
            let l = p.checks.remove(i);
            let pos = l.args[..l.arity as usize]
                .iter()
                .position(|&a| a == p.param)
                .expect("a literal checkable at a step names its parameter");
            p.source = Some((l, pos as u8));
        }
    }
    (plan, nullary)
}

/// The time-model category from the action's definition: no parameters and no effects is
/// waiting; moving a player is travel; creating an object or a name starting with `fill`
/// is filling; special effects mean processing; the rest is manipulation.
fn derive_category(
    a: &ActionDefJson,
    precons: &[Lit],
    immediate: &[Lit],
    effects: &[EffectTree],
    predicates: &[PredicateDef],
) -> ActionCategory {
    if precons.is_empty() && immediate.is_empty() && effects.is_empty() {
        return ActionCategory::Noop;
    }
    let moves_player = immediate
        .iter()
        .any(|l| l.value && predicates[l.pred as usize].name == "loc");
    if moves_player {
        return ActionCategory::Move;
    }
    let creates = effects.iter().any(|t| {
        t.nodes
            .iter()
            .any(|n| matches!(n.kind, EffectKind::Creation { .. }))
    });
    if creates || a.name.starts_with("fill") {
        return ActionCategory::Fill;
    }
    if !effects.is_empty() {
        return ActionCategory::Process;
    }
    ActionCategory::Manipulate
}
