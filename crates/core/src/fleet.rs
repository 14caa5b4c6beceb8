//! The configured fleet resolved into indexed tables, so samples carry a `u32` truck index and analyzers
//! look up model parameters without hashing strings on the hot path.

use std::collections::HashMap;

use crate::config::{Config, TruckModel};

#[derive(Debug, Clone)]
pub struct Fleet {
    /// Equipment ids, sorted; a sample's `truck` indexes this.
    pub trucks: Vec<String>,
    /// Model index of each truck.
    pub truck_model: Vec<usize>,
    /// Model names, sorted.
    pub model_names: Vec<String>,
    pub models: Vec<TruckModel>,
    by_id: HashMap<Vec<u8>, u32>,
}

impl Fleet {
    pub fn from_config(config: &Config) -> Fleet {
        let model_names: Vec<String> = config.truck_models.keys().cloned().collect();
        let models: Vec<TruckModel> = config.truck_models.values().cloned().collect();
        let mut trucks = Vec::new();
        let mut truck_model = Vec::new();
        let mut by_id = HashMap::new();
        for (i, (id, model)) in config.fleet.iter().enumerate() {
            trucks.push(id.clone());
            // validate() guarantees the model exists.
            truck_model.push(model_names.iter().position(|m| m == model).unwrap_or(0));
            by_id.insert(id.as_bytes().to_vec(), i as u32);
        }
        Fleet {
            trucks,
            truck_model,
            model_names,
            models,
            by_id,
        }
    }

    pub fn lookup(&self, equipment_id: &[u8]) -> Option<u32> {
        self.by_id.get(equipment_id).copied()
    }

    pub fn len(&self) -> usize {
        self.trucks.len()
    }

    pub fn is_empty(&self) -> bool {
        self.trucks.is_empty()
    }

    pub fn model_of(&self, truck: u32) -> &TruckModel {
        &self.models[self.truck_model[truck as usize]]
    }

    pub fn model_name_of(&self, truck: u32) -> &str {
        &self.model_names[self.truck_model[truck as usize]]
    }

    pub fn name_of(&self, truck: u32) -> &str {
        &self.trucks[truck as usize]
    }
}
