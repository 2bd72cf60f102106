//! How messages name a Python object: its shape as Python prints it, an array's dtype and
//! shape, or else its type. Used by the argument extractors and the conversions alike.

use numpy::{PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyTypeMethods;

/// `(4096, 2)`, `(4096,)` or `()`, as Python prints a shape.
pub fn shape_str(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => {
            let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
            format!("({})", dims.join(", "))
        }
    }
}

pub fn describe_array(array: &Bound<'_, PyUntypedArray>) -> String {
    let dtype = array
        .dtype()
        .str()
        .map_or_else(|_| "unknown dtype".to_string(), |s| s.to_string());
    format!("{dtype} array of shape {}", shape_str(array.shape()))
}

/// `float32 array of shape (4096,)` for an array, else the Python type name.
pub fn describe(obj: &Bound<'_, PyAny>) -> String {
    match obj.cast::<PyUntypedArray>() {
        Ok(array) => describe_array(array),
        Err(_) => obj
            .get_type()
            .name()
            .map_or_else(|_| "object".to_string(), |n| n.to_string()),
    }
}
