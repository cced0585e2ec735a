//! The `Actuator` contract, the simulated actuator timeline (durations, deadlines, noise, faults) and the iceoryx2 actuator protocol for external robot processes.
