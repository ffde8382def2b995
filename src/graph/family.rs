//! Several plans of one model that share every parameter and state value:
//! training on inputs of several shapes (MV6D's variable view counts, sec.
//! 4.6.3), where one static plan holds one shape. Each run goes to the member
//! whose graph inputs have the fed shapes; when the member changes, the new
//! one first takes every parameter and state value (weights, BN statistics,
//! optimizer moments and step) from the previous one, so that the family
//! behaves as one executor whose values live in the member that ran last.

use super::{Executor, Outputs, Plan, ValueKind};
use crate::tensor::{Tensor, TensorInfo};
use crate::{Error, Result};

pub struct PlanFamily<E: Executor> {
    members: Vec<E>,
    /// The member that holds the current values.
    active: usize,
}

impl<E: Executor> PlanFamily<E> {
    /// Every member must name the same parameters and state values with the same infos.
    pub fn new(members: Vec<E>) -> Result<PlanFamily<E>> {
        let first = members.first().ok_or_else(|| Error::Invalid("a plan family needs at least one plan".into()))?;
        let want = first.persistent_values();
        for (i, m) in members.iter().enumerate().skip(1) {
            let have = m.persistent_values();
            if let Some((n, info, _)) =
                want.iter().find(|w| !have.contains(w)).or_else(|| have.iter().find(|h| !want.contains(h)))
            {
                return Err(Error::Invalid(format!(
                    "plan {i} of the family differs from plan 0 in its parameter or state '{n}' ({info}): the plans \
                        must be of one model"
                )));
            }
        }
        Ok(PlanFamily { members, active: 0 })
    }

    pub fn members(&self) -> usize {
        self.members.len()
    }

    /// The member whose every graph input fed here has the fed tensor's info.
    fn member_for(&self, inputs: &[(&str, &Tensor)]) -> Result<usize> {
        let fits = |e: &E| {
            let g = e.plan().graph();
            inputs.iter().all(|(name, t)| {
                g.find(name).is_some_and(|v| g.value(v).kind == ValueKind::Input && g.info(v) == &t.info())
            })
        };
        if fits(&self.members[self.active]) {
            return Ok(self.active);
        }
        self.members.iter().position(fits).ok_or_else(|| {
            let fed: Vec<String> = inputs.iter().map(|(n, t)| format!("{n} {}", t.info())).collect();
            Error::Shape(format!("no plan of the family takes these inputs: {}", fed.join(", ")))
        })
    }

    /// Makes member `i` the one holding the values.
    fn switch_to(&mut self, i: usize) -> Result<()> {
        if i == self.active {
            return Ok(());
        }
        let (to, from) = if i < self.active {
            let (lo, hi) = self.members.split_at_mut(self.active);
            (&mut lo[i], &hi[0])
        } else {
            let (lo, hi) = self.members.split_at_mut(i);
            (&mut hi[0], &lo[self.active])
        };
        to.take_persistent_from(from)?;
        self.active = i;
        Ok(())
    }
}

impl<E: Executor> Executor for PlanFamily<E> {
    fn plan(&self) -> &Plan {
        self.members[self.active].plan()
    }
    fn run(&mut self, inputs: &[(&str, &Tensor)]) -> Result<Outputs> {
        let i = self.member_for(inputs)?;
        self.switch_to(i)?;
        self.members[i].run(inputs)
    }
    fn set_parameter(&mut self, name: &str, t: &Tensor) -> Result<()> {
        self.members[self.active].set_parameter(name, t)
    }
    fn set_state(&mut self, name: &str, t: &Tensor) -> Result<()> {
        self.members[self.active].set_state(name, t)
    }
    fn read_value(&self, name: &str) -> Result<Tensor> {
        self.members[self.active].read_value(name)
    }
    fn persistent_values(&self) -> Vec<(String, TensorInfo, ValueKind)> {
        self.members[self.active].persistent_values()
    }
}
