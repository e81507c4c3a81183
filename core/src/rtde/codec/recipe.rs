//! Recipes (the fields a data package carries, in order) and data packages.
use super::*;

/// One entry of a recipe reply: the variable's type, or why it cannot be had.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecipeEntry {
    Field(FieldType),
    /// The controller does not know the variable.
    NotFound,
    /// An input the controller already gave to another client.
    InUse,
}

impl RecipeEntry {
    pub(super) fn name(self) -> &'static str {
        match self {
            RecipeEntry::Field(t) => t.name(),
            RecipeEntry::NotFound => "NOT_FOUND",
            RecipeEntry::InUse => "IN_USE",
        }
    }

    pub(super) fn from_name(s: &str) -> Option<RecipeEntry> {
        match s {
            "NOT_FOUND" => Some(RecipeEntry::NotFound),
            "IN_USE" => Some(RecipeEntry::InUse),
            other => FieldType::from_name(other).map(RecipeEntry::Field),
        }
    }
}

/// A data package (`U`): a recipe id and the fields packed as that recipe says.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DataPackage {
    pub recipe_id: u8,
    /// Packed field bytes; [`Recipe::unpack`] reads them.
    pub payload: Vec<u8>,
}

/// A recipe: the ordered field types of the data packages of one recipe id.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Recipe {
    pub id: u8,
    pub names: Vec<String>,
    pub types: Vec<FieldType>,
}

impl Recipe {
    /// Bytes of one packed data package payload (without the recipe id).
    pub fn payload_len(&self) -> usize {
        self.types.iter().map(|t| t.size()).sum()
    }

    /// Index of a variable.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Packs values into a data package; every value must have its field's type.
    pub fn pack(&self, values: &[Value]) -> Result<DataPackage, DecodeError> {
        if values.len() != self.types.len() {
            return Err(DecodeError::RecipeMismatch { expected: self.types.len(), got: values.len() });
        }
        let mut payload = Vec::with_capacity(self.payload_len());
        for (i, (v, t)) in values.iter().zip(&self.types).enumerate() {
            if v.field_type() != *t {
                return Err(DecodeError::WrongFieldType { index: i, expected: t.name(), got: v.field_type().name() });
            }
            v.write(&mut payload);
        }
        Ok(DataPackage { recipe_id: self.id, payload })
    }

    /// Unpacks a data package of this recipe.
    pub fn unpack(&self, data: &DataPackage) -> Result<Vec<Value>, DecodeError> {
        if data.recipe_id != self.id {
            return Err(DecodeError::UnknownRecipe(data.recipe_id));
        }
        if data.payload.len() != self.payload_len() {
            return Err(DecodeError::PayloadLength { expected: self.payload_len(), got: data.payload.len() });
        }
        let mut r = Reader::new(&data.payload);
        self.types.iter().map(|t| Value::read(*t, &mut r)).collect()
    }
}
