//! The error every layer raises for a request it cannot carry out as given.
//!
//! Layer 0: the command line maps it to exit code 2 (a usage, configuration or
//! input error: nothing was done, or a file needs repair), wherever it was raised.

/// A request that cannot be carried out as given: an option outside its domain, an
/// input file that does not parse as its format, an output directory that cannot be made.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);
