//! Building parameters by name and loading / saving them with PyTorch's key names:
//! `allday-layers`' [`Params`], re-exported where the networks' users have always found it.

pub use allday_layers::params::*;

pub(crate) use crate::network::Network;
