//! The `Actuator` contract, the simulated actuator timeline (durations, deadlines, noise,
//! faults) and the iceoryx2 actuator protocol for external robot processes.
//!
//! - [`api`]: the contract: `Copy` command / status types with fixed-capacity strings, one
//!   error enum per operation, the [`api::Actuator`] trait. Free of implementation.
//! - [`time`]: [`time::MonoTime`] / [`time::Nanos`] and the injected [`time::Clock`]
//!   (real monotonic clock, mock clock with a handle).
//! - [`cycle`]: the periodic execution loop on absolute deadlines (skip ahead on overrun)
//!   with a non-allocating wake-up latency [`histogram`]; [`peer`]: cyclictest, stress-ng
//!   load, steal time and RSS, the machine limit timing is compared with; [`rt`]: pinning, `SCHED_FIFO`,
//!   `mlockall` under an Off / Warn / Strict policy, and machine facts for reports.
//! - [`sim`]: the simulated actuator over any [`sim::World`]; [`timeline`]: the action time
//!   model, noise, fault injection; [`world`]: `pace-sim` as the world.
//! - [`protocol`] (wire format, see `drivers/PROTOCOL.md`) and [`ipc`]: the iceoryx2
//!   transport, [`ipc::Iceoryx2Actuator`] (executive side) and [`ipc::ActuatorServer`]
//!   (robot side); [`serve`]: `pace actuator`.
//! - [`conformance`]: the suite every actuator implementation must pass;
//!   `alloc_count` (feature `testing`): the counting allocator of the no-allocation tests.
//!
//! ```
//! use pace_drivers::api::{Actuator, ActuatorStatus};
//! use pace_drivers::sim::SimActuator;
//! use pace_drivers::time::{MockClock, Nanos};
//! use pace_drivers::timeline::{TimeModel, TimelineConfig};
//! use pace_drivers::world::{SimWorld, command_for};
//!
//! let world = SimWorld::load("synchronous/0_cheese_sandwich", Some(42)).unwrap();
//! let problem = world.problem().clone();
//! let (clock, handle) = MockClock::mock();
//! let cfg = TimelineConfig { model: TimeModel::scaled(0.01), ..TimelineConfig::default() };
//! let mut actuator = SimActuator::new(world.clone(), world.initial_state(), clock, cfg);
//!
//! let first = problem.valid_actions(&world.initial_state())[0];
//! let accepted = actuator.submit(&command_for(&problem, 0, &first, &TimeModel::scaled(0.01))).unwrap();
//! assert_eq!(accepted.expected_end - accepted.start, Nanos::from_millis(30)); // move: 3 s x 0.01
//! handle.advance(Nanos::from_millis(30));
//! assert!(matches!(actuator.poll().unwrap(), ActuatorStatus::Done { .. }));
//! ```

#[cfg(feature = "testing")]
pub mod alloc_count;
pub mod api;
pub mod conformance;
pub mod cycle;
pub mod histogram;
pub mod ipc;
pub mod peer;
pub mod protocol;
pub mod rt;
pub mod serve;
pub mod sim;
pub mod time;
pub mod timeline;
pub mod world;
