//! Parameter structs whose public names are written once: [`parameter_names!`] turns one
//! `field => "name"` table into the name list, `values()` and `set()` of a struct of
//! `f64` fields, and fails to compile if the table misses one of the struct's fields.

/// Implements, for a plain struct of `f64` fields, from one `field => "name"` table:
/// the `pub const` list of names, `values()` (the `(name, value)` pairs in table order)
/// and `set(name, value)` (an [`crate::GimbalError::UnknownName`] listing the valid
/// names otherwise; the result is not validated).
macro_rules! parameter_names {
    (
        $(#[$doc:meta])*
        $names:ident for $ty:ty, $kind:literal {
            $($field:ident => $name:literal),+ $(,)?
        }
    ) => {
        $(#[$doc])*
        pub const $names: [&str; [$($name),+].len()] = [$($name),+];

        impl $ty {
            #[doc = concat!(
                "The parameters as `(name, value)` pairs, in [`", stringify!($names), "`] order."
            )]
            pub fn values(&self) -> [(&'static str, f64); $names.len()] {
                // Destructured without `..`, so a field left out of the table is an error.
                let Self { $($field),+ } = *self;
                [$(($name, $field)),+]
            }

            #[doc = concat!(
                "Sets one parameter by its name in [`", stringify!($names), "`]; the result ",
                "is not validated."
            )]
            pub fn set(&mut self, name: &str, value: f64) -> $crate::error::Result<()> {
                let slot = match name {
                    $($name => &mut self.$field,)+
                    _ => {
                        return Err($crate::error::GimbalError::UnknownName {
                            kind: $kind.into(),
                            name: name.into(),
                            valid: $names.join(", "),
                        })
                    }
                };
                *slot = value;
                Ok(())
            }
        }
    };
}

pub(crate) use parameter_names;
