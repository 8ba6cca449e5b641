//! RTDE recipes: the variables of one data package, their types and order, and the package's
//! payload laid out by them.

use crate::codec::{DecodeError, bad, kind};
use crate::types::{Type, Value};

/// A recipe: the variables of one data package, with their types, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Recipe {
    /// Recipe id.
    pub id: u8,
    /// Names.
    pub names: Vec<String>,
    /// Types.
    pub types: Vec<Type>,
    size: usize,
}

impl Recipe {
    /// A recipe from names and types (same length).
    pub fn new(id: u8, names: Vec<String>, types: Vec<Type>) -> Self {
        let size = types.iter().map(|t| t.size()).sum();
        Self { id, names, types, size }
    }

    /// Serialized size of the fields (bytes, without recipe id).
    pub fn size(&self) -> usize {
        self.size
    }

    /// Index of a variable.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Decodes a data package's fields into `out` (cleared first; reuse it to avoid allocation).
    pub fn unpack_into(&self, payload: &[u8], out: &mut Vec<Value>) -> Result<(), DecodeError> {
        if payload.len() != self.size {
            return Err(bad(
                kind::DATA,
                format!("recipe {} needs {} bytes of fields, got {}", self.id, self.size, payload.len()),
            ));
        }
        out.clear();
        let mut at = 0;
        for t in &self.types {
            let n = t.size();
            out.push(t.decode(&payload[at..at + n]));
            at += n;
        }
        Ok(())
    }

    /// Decodes a data package's fields.
    pub fn unpack(&self, payload: &[u8]) -> Result<Vec<Value>, DecodeError> {
        let mut v = Vec::with_capacity(self.types.len());
        self.unpack_into(payload, &mut v)?;
        Ok(v)
    }

    /// Appends the fields (one value per variable, of its type) to `out`.
    pub fn pack(&self, values: &[Value], out: &mut Vec<u8>) -> Result<(), String> {
        if values.len() != self.types.len() {
            return Err(format!("recipe {} has {} fields, {} values given", self.id, self.types.len(), values.len()));
        }
        for ((v, t), n) in values.iter().zip(&self.types).zip(&self.names) {
            if v.kind() != *t {
                return Err(format!("`{n}` is {}, the value is {}", t.name(), v.kind().name()));
            }
            v.encode(out);
        }
        Ok(())
    }
}
