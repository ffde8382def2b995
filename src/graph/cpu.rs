//! Runs a `Plan` through each op's CPU reference: the oracle every GPU run is
//! compared with. Same schedule, same API as `GpuExecutor`.

use super::plan::Plan;
use super::{Outputs, ValueId, ValueKind};
use crate::tensor::Tensor;
use crate::{Error, Result};
use std::collections::HashMap;

pub struct CpuExecutor {
    plan: Plan,
    /// Parameters, state (starting as zeros) and the graph's constants.
    persistent: HashMap<ValueId, Tensor>,
}

impl CpuExecutor {
    pub fn new(plan: &Plan) -> CpuExecutor {
        let g = plan.graph();
        let persistent = (0..g.values().len())
            .map(ValueId)
            .filter(|&v| g.value(v).kind == ValueKind::State)
            .map(|v| (v, Tensor::zeros(g.dtype(v), g.shape(v).clone())))
            .chain(g.constants().map(|(v, t)| (v, t.clone())))
            .collect();
        CpuExecutor { plan: plan.clone(), persistent }
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    fn set(&mut self, name: &str, t: &Tensor, kind: ValueKind) -> Result<()> {
        let g = self.plan.graph();
        let v = g
            .find(name)
            .filter(|&v| g.value(v).kind == kind)
            .ok_or_else(|| Error::Invalid(format!("the graph has no {kind:?} named '{name}'")))?;
        if t.info() != *g.info(v) {
            return Err(Error::Shape(format!("'{name}' is {}, got a {} tensor", g.info(v), t.info())));
        }
        self.persistent.insert(v, t.clone());
        Ok(())
    }

    pub fn set_parameter(&mut self, name: &str, t: &Tensor) -> Result<()> {
        self.set(name, t, ValueKind::Parameter)
    }
    pub fn set_state(&mut self, name: &str, t: &Tensor) -> Result<()> {
        self.set(name, t, ValueKind::State)
    }
    /// A parameter or state tensor.
    pub fn read_value(&self, name: &str) -> Result<Tensor> {
        let g = self.plan.graph();
        g.find(name)
            .and_then(|v| self.persistent.get(&v))
            .cloned()
            .ok_or_else(|| Error::Invalid(format!("no parameter or state named '{name}' has a value")))
    }

    pub fn run(&mut self, inputs: &[(&str, &Tensor)]) -> Result<Outputs> {
        let g = self.plan.graph();
        let mut env: HashMap<ValueId, Tensor> = HashMap::new();
        for (name, t) in inputs {
            let v = g
                .find(name)
                .filter(|&v| g.value(v).kind == ValueKind::Input)
                .ok_or_else(|| Error::Invalid(format!("the graph has no Input named '{name}'")))?;
            if t.info() != *g.info(v) {
                return Err(Error::Shape(format!("'{name}' is {}, got a {} tensor", g.info(v), t.info())));
            }
            env.insert(v, (*t).clone());
        }
        for (i, val) in g.values().iter().enumerate() {
            let v = ValueId(i);
            match val.kind {
                ValueKind::Input if !env.contains_key(&v) => {
                    return Err(Error::Invalid(format!("input '{}' ({}) was not given", g.label(v), val.info)));
                }
                ValueKind::Parameter if !self.persistent.contains_key(&v) => {
                    return Err(Error::Invalid(format!("parameter '{}' ({}) was never set", g.label(v), val.info)));
                }
                _ => {}
            }
        }
        for &nid in self.plan.schedule() {
            let node = g.node(nid);
            let ins: Vec<&Tensor> = node
                .inputs
                .iter()
                .map(|v| env.get(v).or_else(|| self.persistent.get(v)))
                .collect::<Option<_>>()
                .ok_or_else(|| {
                    Error::Invalid(format!("node {} ({}) has an input with no value", nid.0, node.op.name()))
                })?;
            let outs = node.op.cpu(&ins).map_err(|e| e.context(format_args!("node {} ({})", nid.0, node.op.name())))?;
            for (&v, t) in node.outputs.iter().zip(outs) {
                // An in-place update replaces its parameter or state for the next run too.
                if let Some(base) = g.value(v).updates {
                    self.persistent.insert(base, t.clone());
                }
                env.insert(v, t);
            }
        }
        let outputs = g
            .outputs()
            .iter()
            .map(|(name, v)| {
                let t = env.get(v).or_else(|| self.persistent.get(v)).cloned();
                t.map(|t| (name.clone(), t)).ok_or_else(|| Error::Invalid(format!("output '{name}' was not computed")))
            })
            .collect::<Result<_>>()?;
        Ok(Outputs(outputs))
    }
}
