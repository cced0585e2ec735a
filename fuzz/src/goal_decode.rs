//! Target `goal_decode`: the supervisor's message decoders
//! (`pace_executive::supervise::proto`, `executive/SUPERVISOR.md`): `GoalRequest::decode`
//! and the intake's resolution of the goal (`supervise::resolve`), `GoalResponse::decode`,
//! `ResultMsg::decode` and `StatusMsg::decode`, each message built from raw bytes as the
//! reader finds them in shared memory ([`crate::raw::from_bytes`]).
//!
//! Input: byte 0 picks the message (0 goal request, 1 goal response, 2 result, 3 status,
//! modulo 4); the rest are its bytes (zero-padded). A decoded message must re-encode and
//! decode to the same value, its texts must fit their fields, and a goal the intake
//! accepts must name an instance that loads (the episode it would run).

use pace_executive::supervise::proto::{
    DETAIL_BYTES, GoalRequest, GoalResponse, NAME_BYTES, PATH_BYTES, PREFIX_BYTES, ResultMsg,
    SUMMARY_BYTES, StatusMsg, TASK_BYTES,
};
use pace_sim::Problem;

use crate::raw::from_bytes;

/// The target.
pub fn run(data: &[u8]) {
    let Some((&kind, bytes)) = data.split_first() else {
        return;
    };
    match kind % 4 {
        0 => request(bytes),
        1 => response(bytes),
        2 => result(bytes),
        _ => status(bytes),
    }
}

fn request(bytes: &[u8]) {
    let m: GoalRequest = from_bytes(bytes);
    let Ok(g) = m.decode() else {
        return;
    };
    assert!(!g.task.is_empty() && g.task.len() <= TASK_BYTES, "{g:?}");
    assert!(
        g.method
            .as_ref()
            .is_none_or(|s| !s.is_empty() && s.len() <= NAME_BYTES)
    );
    assert!(
        g.dataset
            .as_ref()
            .is_none_or(|s| !s.is_empty() && s.len() <= NAME_BYTES)
    );
    let again = GoalRequest::encode(&g).expect("a decoded goal fits its fields");
    assert_eq!(
        again.decode().as_ref(),
        Ok(&g),
        "a goal re-encodes to itself"
    );
    // What the supervisor does next with it: an accepted goal must be runnable.
    if let Ok((task, seed, method)) = pace_executive::supervise::resolve(&g, "pace") {
        assert_eq!(seed, g.seed);
        assert!(pace_executive::config::MethodConfig::preset(&method).is_some());
        if let Err(e) = Problem::load_instance(&task, Some(seed)) {
            panic!("accepted goal {task} seed {seed} does not load: {e:?}");
        }
    }
}

fn response(bytes: &[u8]) {
    let m: GoalResponse = from_bytes(bytes);
    let Ok(a) = m.decode() else {
        return;
    };
    assert!(a.detail.len() <= DETAIL_BYTES);
    assert_eq!(
        GoalResponse::encode(&a).decode().as_ref(),
        Ok(&a),
        "an answer re-encodes to itself"
    );
}

fn result(bytes: &[u8]) {
    let m: Box<ResultMsg> = Box::new(from_bytes(bytes));
    let Ok(r) = m.decode() else {
        return;
    };
    assert!(r.detail.len() <= DETAIL_BYTES && r.trace.len() <= PATH_BYTES);
    assert!(r.summary.len() <= SUMMARY_BYTES);
    let again = ResultMsg::encode(&r).expect("a decoded result fits its fields");
    assert_eq!(
        again.decode().as_ref(),
        Ok(&r),
        "a result re-encodes to itself"
    );
    // The client parses the summary as JSON; a malformed one is an error, not a panic.
    let _ = serde_json::from_str::<serde_json::Value>(&r.summary);
}

fn status(bytes: &[u8]) {
    let m: StatusMsg = from_bytes(bytes);
    let Ok(s) = m.decode() else {
        return;
    };
    assert!(s.task.len() <= TASK_BYTES && s.method.len() <= NAME_BYTES);
    assert!(s.episode_prefix.len() <= PREFIX_BYTES && s.detail.len() <= DETAIL_BYTES);
    let again = StatusMsg::encode(&s).decode().expect("a status re-encodes");
    // The times go through f64 seconds; everything else must come back exactly.
    assert_eq!(
        (again.state, again.pid, again.goal_id, again.step, again.seq),
        (s.state, s.pid, s.goal_id, s.step, s.seq)
    );
    assert_eq!(
        (
            &again.task,
            &again.method,
            &again.episode_prefix,
            &again.detail
        ),
        (&s.task, &s.method, &s.episode_prefix, &s.detail)
    );
    let _ = serde_json::to_string(&s);
}
