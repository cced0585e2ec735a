//! Predicate ids of the Robotouille kitchen domain, looked up once by name, for the
//! planners that read kitchen facts directly (the A* heuristic and the recipe).

use crate::domain::Domain;

/// The kitchen predicates the planners read; [`KitchenPreds::of`] is `None` for a domain
/// that lacks any of them (the planners then fall back to domain-independent behaviour).
#[derive(Debug, Clone, Copy)]
pub(crate) struct KitchenPreds {
    pub item_at: u16,
    pub item_on: u16,
    pub atop: u16,
    pub clear: u16,
    pub has_item: u16,
    pub loc: u16,
    pub iscut: u16,
    pub iscooked: u16,
    pub iscooking: u16,
    pub isfried: u16,
    pub isfryable: u16,
    pub isfryableifcut: u16,
    pub isboard: u16,
    pub isstove: u16,
    pub isfryer: u16,
    pub issink: u16,
    pub addedto: u16,
    pub in_: u16,
    pub isboiling: u16,
    pub container_at: u16,
    pub has_container: u16,
    pub container_empty: u16,
    pub ispot: u16,
}

impl KitchenPreds {
    pub(crate) fn of(d: &Domain) -> Option<Self> {
        let p = |n: &str| d.pred_by_name.get(n).copied();
        Some(Self {
            item_at: p("item_at")?,
            item_on: p("item_on")?,
            atop: p("atop")?,
            clear: p("clear")?,
            has_item: p("has_item")?,
            loc: p("loc")?,
            iscut: p("iscut")?,
            iscooked: p("iscooked")?,
            iscooking: p("iscooking")?,
            isfried: p("isfried")?,
            isfryable: p("isfryable")?,
            isfryableifcut: p("isfryableifcut")?,
            isboard: p("isboard")?,
            isstove: p("isstove")?,
            isfryer: p("isfryer")?,
            issink: p("issink")?,
            addedto: p("addedto")?,
            in_: p("in")?,
            isboiling: p("isboiling")?,
            container_at: p("container_at")?,
            has_container: p("has_container")?,
            container_empty: p("container_empty")?,
            ispot: p("ispot")?,
        })
    }
}
