//! Budget-bounded streaming reasoning sessions to OpenAI-compatible inference servers
//! (vLLM, llama.cpp, SGLang, generic), their dialects, and the synthetic reasoning server.
//!
//! The executive's reasoning thread owns a [`Session`]; the watchdog holds a [`Cutter`]
//! and ends a running thought at the deadline; the budget allocator reads the live
//! [`SpeedEstimator`]. Without a GPU, [`synthetic::SyntheticServer`] speaks the same
//! protocol over loopback and simulates a reasoning model whose right answers come from
//! an [`Oracle`].
//!
//! # Example: a budgeted think against the synthetic server
//!
//! ```
//! use pace_llm_bridge::synthetic::{SyntheticConfig, SyntheticServer, PromptListOracle};
//! use pace_llm_bridge::{Dialect, ServerConfig, Session, StopReason, Template, Delimiters, ThinkRequest};
//! use std::sync::Arc;
//!
//! // A fast synthetic model (2000 tokens/s) that always wants to think for long.
//! let cfg = SyntheticConfig {
//!     tokens_per_s: 2000.0,
//!     think_median_tokens: 5000.0,
//!     ..SyntheticConfig::default()
//! };
//! let server = SyntheticServer::start(cfg, Arc::new(PromptListOracle)).unwrap();
//!
//! let mut session = Session::new(ServerConfig::new(server.url(), Dialect::Vllm)).unwrap();
//! let user = "Observation: ...\nValid Actions:\nmove(robot1, table1)\npick(robot1, lettuce1)\n\nAnswer with a line `Action: <action>`.";
//! let prompt = Template::ChatMl.apply(None, user, &Delimiters::default());
//! let mut req = ThinkRequest::new(prompt, 40);
//! req.c_output = 30;
//! let out = session.think(&req).unwrap();
//! assert_eq!(out.stop_reason, StopReason::HardBudget);
//! assert_eq!(out.thinking_tokens, 40); // exact: the server reports usage per chunk
//! assert!(out.answer.contains("Action:"));
//! ```

pub mod constraint;
pub mod dialect;
pub mod error;
pub mod oracle;
#[cfg(feature = "testing")]
pub mod real_server;
pub mod session;
pub mod speed;
pub mod sse;
pub mod synthetic;
pub mod template;

pub use constraint::ConstraintField;
pub use dialect::{ChatAnswer, Dialect, Endpoint, Sampling, ThinkEnd};
pub use error::{
    ApiError, ErrorCode, OracleError, Phase, ProbeError, ServeError, StreamErrorForm, ThinkError,
};
pub use oracle::{Oracle, OracleReply, PlanStep};
pub use session::{
    BudgetEnforcement, ChatParts, Cutter, EndedBy, EventKind, ServerConfig, Session, StopReason,
    ThinkEvent, ThinkOutcome, ThinkRequest, ThinkTimings, TokenSource,
};
pub use speed::{SpeedEstimator, SpeedSnapshot};
pub use template::{Delimiters, Template};
