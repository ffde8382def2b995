//! Operator attributes as they arrive from the CLI (`--attr stride=2,2`) or
//! from code, and typed access to them.

use crate::{Error, Result};
use std::collections::BTreeMap;
use std::fmt;

#[derive(Clone, Debug, PartialEq)]
pub enum AttrValue {
    Int(i64),
    Float(f64),
    Bool(bool),
    List(Vec<f64>),
    Str(String),
}

impl AttrValue {
    /// `true`/`false`, an integer, a float, a comma-separated list of numbers, or a word.
    pub fn parse(s: &str) -> AttrValue {
        let s = s.trim();
        match s {
            "true" => return AttrValue::Bool(true),
            "false" => return AttrValue::Bool(false),
            _ => {}
        }
        if let Ok(i) = s.parse::<i64>() {
            return AttrValue::Int(i);
        }
        if let Ok(f) = s.parse::<f64>() {
            return AttrValue::Float(f);
        }
        if s.contains(',') {
            let parts: Option<Vec<f64>> = s.split(',').map(|p| p.trim().parse::<f64>().ok()).collect();
            if let Some(v) = parts {
                return AttrValue::List(v);
            }
        }
        AttrValue::Str(s.to_string())
    }
}

impl fmt::Display for AttrValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AttrValue::Int(i) => write!(f, "{i}"),
            AttrValue::Float(x) => write!(f, "{x}"),
            AttrValue::Bool(b) => write!(f, "{b}"),
            AttrValue::List(v) => write!(f, "{}", v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",")),
            AttrValue::Str(s) => f.write_str(s),
        }
    }
}

/// Named attribute values for one op.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Attrs {
    op: String,
    values: BTreeMap<String, AttrValue>,
}

impl Attrs {
    pub fn new(op: &str) -> Attrs {
        Attrs { op: op.to_string(), values: BTreeMap::new() }
    }

    /// The op these attributes are for (for error messages).
    pub fn op(&self) -> &str {
        &self.op
    }

    /// Parses `NAME=VALUE` strings.
    pub fn parse(op: &str, items: &[String]) -> Result<Attrs> {
        let mut a = Attrs::new(op);
        for item in items {
            let (k, v) = item
                .split_once('=')
                .ok_or_else(|| Error::Attr(format!("{op}: attribute '{item}' is not NAME=VALUE")))?;
            let k = k.trim();
            if a.values.insert(k.to_string(), AttrValue::parse(v)).is_some() {
                return Err(Error::Attr(format!("{op}: attribute '{k}' is given twice")));
            }
        }
        Ok(a)
    }

    pub fn set(mut self, name: &str, v: AttrValue) -> Attrs {
        self.values.insert(name.to_string(), v);
        self
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.values.keys().map(|k| k.as_str())
    }

    fn bad(&self, name: &str, want: &str) -> Error {
        Error::Attr(format!("{}: attribute {name}={} is not {want}", self.op, self.values[name]))
    }

    pub fn int(&self, name: &str, default: i64) -> Result<i64> {
        match self.values.get(name) {
            None => Ok(default),
            Some(AttrValue::Int(i)) => Ok(*i),
            Some(AttrValue::Float(f)) if f.fract() == 0.0 && f.abs() < 9e15 => Ok(*f as i64),
            Some(_) => Err(self.bad(name, "an integer")),
        }
    }

    /// A non-negative integer that fits `usize` (a count, a size).
    pub fn usize(&self, name: &str, default: usize) -> Result<usize> {
        let v = self.int(name, default as i64)?;
        usize::try_from(v).map_err(|_| self.bad(name, "a non-negative integer"))
    }

    pub fn u64(&self, name: &str, default: u64) -> Result<u64> {
        match self.values.get(name) {
            None => Ok(default),
            Some(AttrValue::Int(i)) if *i >= 0 => Ok(*i as u64),
            Some(_) => Err(self.bad(name, "a non-negative integer")),
        }
    }

    pub fn float(&self, name: &str, default: f64) -> Result<f64> {
        match self.values.get(name) {
            None => Ok(default),
            Some(AttrValue::Int(i)) => Ok(*i as f64),
            Some(AttrValue::Float(f)) => Ok(*f),
            Some(_) => Err(self.bad(name, "a number")),
        }
    }

    pub fn bool(&self, name: &str, default: bool) -> Result<bool> {
        match self.values.get(name) {
            None => Ok(default),
            Some(AttrValue::Bool(b)) => Ok(*b),
            Some(AttrValue::Int(0)) => Ok(false),
            Some(AttrValue::Int(1)) => Ok(true),
            Some(_) => Err(self.bad(name, "true or false")),
        }
    }

    pub fn floats(&self, name: &str, default: &[f64]) -> Result<Vec<f64>> {
        match self.values.get(name) {
            None => Ok(default.to_vec()),
            Some(AttrValue::Int(i)) => Ok(vec![*i as f64]),
            Some(AttrValue::Float(f)) => Ok(vec![*f]),
            Some(AttrValue::List(v)) => Ok(v.clone()),
            Some(_) => Err(self.bad(name, "a comma-separated list of numbers")),
        }
    }

    pub fn ints(&self, name: &str, default: &[i64]) -> Result<Vec<i64>> {
        let d: Vec<f64> = default.iter().map(|&i| i as f64).collect();
        let v = self.floats(name, &d)?;
        if v.iter().any(|x| x.fract() != 0.0) {
            return Err(self.bad(name, "a comma-separated list of integers"));
        }
        Ok(v.into_iter().map(|x| x as i64).collect())
    }

    pub fn string(&self, name: &str, default: &str) -> Result<String> {
        match self.values.get(name) {
            None => Ok(default.to_string()),
            Some(AttrValue::Str(s)) => Ok(s.clone()),
            Some(v) => Ok(v.to_string()),
        }
    }
}
