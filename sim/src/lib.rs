//! The Robotouille world model.
