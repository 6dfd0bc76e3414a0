//! allday
