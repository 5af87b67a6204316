//! `skip_serializing_if` predicates of the configuration tables: a field left at its default is not
//! written, so configs written before the field existed stay byte-identical.

/// `true` for 1 (a count whose default is one: one run, one start, one cell).
pub fn is_one(v: &usize) -> bool {
    *v == 1
}

/// `true` for the type's zero (a rate, a weight or a count that is off by default).
pub fn is_zero<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}
