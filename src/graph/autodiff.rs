//! Reverse-mode automatic differentiation on the static graph.
//!
//! `Graph::grad(loss, wrt)` appends the backward nodes to the same graph, so
//! forward, backward and optimizer updates compile into one `Plan` and run as
//! one submit. Each op supplies its backward (`Op::backward`) from ops that
//! exist; gradients of values used several times are summed; gradients of
//! broadcast operands are summed back to their shape (`sum_to_shape`).
//! Integer values (indices, argmax) never carry gradients.

use super::{Graph, NodeId, ValueId};
use crate::tensor::{DType, Shape};
use crate::{Error, Result, shape_err};

impl Graph {
    /// Gradients of the scalar `loss` with respect to each of `wrt`
    /// (parameters, inputs or intermediates). A value that does not
    /// influence the loss gets a zero gradient.
    pub fn grad(&mut self, loss: ValueId, wrt: &[ValueId]) -> Result<Vec<ValueId>> {
        if self.dtype(loss) != DType::F32 || self.shape(loss).numel() != 1 {
            return Err(shape_err!("grad: the loss must be a single f32 value, got {}", self.info(loss)));
        }
        let n_nodes = self.nodes().len();
        // Values that depend on some `wrt` value (forward reachability).
        let mut depends = vec![false; self.values().len()];
        for &w in wrt {
            if w.0 >= depends.len() {
                return Err(Error::Invalid(format!("grad: value {} does not belong to this graph", w.0)));
            }
            depends[w.0] = true;
        }
        for i in 0..n_nodes {
            let node = self.node(NodeId(i));
            if node.inputs.iter().any(|v| depends[v.0]) {
                for &o in &node.outputs.clone() {
                    depends[o.0] = true;
                }
            }
        }
        // Seed and walk the nodes in reverse insertion (= reverse topological) order.
        let mut grads: Vec<Option<ValueId>> = vec![None; self.values().len()];
        let seed = self.fill(1.0, DType::F32, self.shape(loss).clone())?;
        grads.resize(self.values().len(), None);
        grads[loss.0] = Some(seed);
        for i in (0..n_nodes).rev() {
            let node = self.node(NodeId(i)).clone();
            let d_out: Vec<Option<ValueId>> = node.outputs.iter().map(|o| grads[o.0]).collect();
            if d_out.iter().all(|d| d.is_none()) || !node.inputs.iter().any(|v| depends[v.0]) {
                continue;
            }
            let d_in = node.op.backward(self, &node.inputs, &node.outputs, &d_out).map_err(|e| match e {
                Error::NotDifferentiable(op) => Error::Invalid(format!(
                    "grad: node {i} ({op}) lies between the loss \
                    and a value it is differentiated by, but has no backward"
                )),
                other => other,
            })?;
            if d_in.len() != node.inputs.len() {
                return Err(Error::Invalid(format!(
                    "{}: backward returned {} gradients for {} inputs",
                    node.op.name(),
                    d_in.len(),
                    node.inputs.len()
                )));
            }
            grads.resize(self.values().len(), None);
            for (&x, d) in node.inputs.iter().zip(d_in) {
                let Some(d) = d else { continue };
                if !depends[x.0] || !self.dtype(x).is_float() {
                    continue;
                }
                if self.shape(d) != self.shape(x) {
                    return Err(Error::Invalid(format!(
                        "{}: backward gave a gradient of shape {} for an input of shape {}",
                        node.op.name(),
                        self.shape(d),
                        self.shape(x)
                    )));
                }
                grads[x.0] = Some(match grads[x.0] {
                    Some(acc) => self.add(acc, d)?,
                    None => d,
                });
            }
        }
        wrt.iter()
            .map(|&w| match grads.get(w.0).copied().flatten() {
                Some(d) => Ok(d),
                None => self.fill(0.0, DType::F32, self.shape(w).clone()),
            })
            .collect()
    }

    /// Sums `x` (of a broadcast shape) back to `target`, the shape of an
    /// operand that was broadcast: over extra leading dims and over dims
    /// where the target has size 1.
    pub fn sum_to_shape(&mut self, x: ValueId, target: &Shape) -> Result<ValueId> {
        let xs = self.shape(x).clone();
        if xs == *target {
            return Ok(x);
        }
        if xs.rank() < target.rank() {
            return Err(shape_err!("sum_to_shape: {xs} has fewer dims than {target}"));
        }
        // One dispatch where the sum_to kernel takes it.
        if crate::ops::reduce::SumTo::fits(&xs, target) {
            return self.apply1(std::sync::Arc::new(crate::ops::reduce::SumTo::new(target.clone())), &[x]);
        }
        let lead = xs.rank() - target.rank();
        let mut v = x;
        if lead > 0 {
            let rest: Vec<i64> = xs.dims()[lead..].iter().map(|&d| d as i64).collect();
            let lead_n: usize = xs.dims()[..lead].iter().product();
            v = self.reshape(v, &[&[lead_n as i64][..], &rest].concat())?;
            v = self.sum(v, 0, false)?;
        }
        for d in 0..target.rank() {
            if target.dims()[d] == 1 && self.shape(v).dims()[d] != 1 {
                v = self.sum(v, d as i64, true)?;
            }
        }
        if self.shape(v) != target {
            return Err(shape_err!("sum_to_shape: {xs} does not broadcast to {target}"));
        }
        Ok(v)
    }

    /// A scalar f32 constant broadcastable against anything.
    pub fn scalar(&mut self, v: f64) -> Result<ValueId> {
        self.fill(v, DType::F32, Shape::scalar())
    }
}
