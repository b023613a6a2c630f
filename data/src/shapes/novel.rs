//! The structural variants held out of training for the novel-structure test split
//! ([`Split::TestNovel`](super::Split::TestNovel)).
//!
//! Every category holds out one variant, named by the structural tags a shape records
//! ([`GeneratedShape::tags`](super::GeneratedShape::tags)): a shape has the variant when its
//! tags include all of [`HeldOutVariant::tags`]. Most variants combine parts that training
//! sees, only never together (arms on a spindle-back chair); the others are a part count
//! (three table legs, four wing engines) or a profile (a gambrel roof, a flared mug lip) that
//! training never sees at all. Train, validation and test never produce a held-out variant;
//! the novel split produces nothing else.
//!
//! The split is enforced by rejection in [`generate_shape`](super::generate_shape): a draw on
//! the wrong side is redrawn from the next stream of the same seed. The first stream is the
//! one a seed always had, so every shape without a held-out variant is unchanged and each
//! split keeps its distribution, conditioned on the variant.

use super::Category;

/// One held-out structural variant of a category.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeldOutVariant {
    /// The category.
    pub category: Category,
    /// The tags a shape must all carry to have the variant.
    pub tags: &'static [&'static str],
    /// What is new about it, for reports and the dataset card.
    pub description: &'static str,
}

impl HeldOutVariant {
    /// Whether a shape with `tags` has this variant.
    pub fn matches(&self, tags: &[&str]) -> bool {
        self.tags.iter().all(|t| tags.contains(t))
    }
}

/// The held-out variants, one per category, in [`Category::ALL`] order.
pub const HELD_OUT: &[HeldOutVariant] = &[
    HeldOutVariant {
        category: Category::Chair,
        tags: &["arms", "spindle_back"],
        description: "arms on a spindle back (composition)",
    },
    HeldOutVariant {
        category: Category::Table,
        tags: &["three_legs"],
        description: "three legs (part count)",
    },
    HeldOutVariant {
        category: Category::Stool,
        tags: &["three_legs", "rungs"],
        description: "rungs between three legs (composition)",
    },
    HeldOutVariant {
        category: Category::Bench,
        tags: &["middle_legs"],
        description: "a middle pair of legs (part count)",
    },
    HeldOutVariant {
        category: Category::Shelf,
        tags: &["cubby", "books"],
        description: "books in a cubby shelf (composition)",
    },
    HeldOutVariant {
        category: Category::Cabinet,
        tags: &["drawer_columns", "legs"],
        description: "two drawer columns on legs (composition)",
    },
    HeldOutVariant {
        category: Category::Bed,
        tags: &["canopy"],
        description: "a canopy frame (part)",
    },
    HeldOutVariant {
        category: Category::Sofa,
        tags: &["rolled_arms", "welded_body"],
        description: "rolled arms on a one-piece body (composition)",
    },
    HeldOutVariant {
        category: Category::Lamp,
        tags: &["tripod_base"],
        description: "a tripod base (part)",
    },
    HeldOutVariant {
        category: Category::Airplane,
        tags: &["four_wing_engines"],
        description: "four wing engines (part count)",
    },
    HeldOutVariant {
        category: Category::Car,
        tags: &["dual_rear_axle"],
        description: "a third axle (part count)",
    },
    HeldOutVariant {
        category: Category::Rocket,
        tags: &["landing_legs"],
        description: "landing legs (part)",
    },
    HeldOutVariant {
        category: Category::Mug,
        tags: &["flared_lip"],
        description: "a flared-lip body (profile)",
    },
    HeldOutVariant {
        category: Category::Bottle,
        tags: &["potion"],
        description: "a round potion body (profile)",
    },
    HeldOutVariant {
        category: Category::House,
        tags: &["gambrel_roof"],
        description: "a gambrel roof (profile)",
    },
    HeldOutVariant {
        category: Category::Tower,
        tags: &["high_rise", "four_tiers"],
        description: "a four-tier high-rise (part count)",
    },
    HeldOutVariant {
        category: Category::Tree,
        tags: &["conifer", "five_tiers"],
        description: "a five-tier conifer (part count)",
    },
];

/// The held-out variant of `category`.
pub fn held_out(category: Category) -> Option<&'static HeldOutVariant> {
    HELD_OUT.iter().find(|v| v.category == category)
}

/// Whether a shape of `category` with `tags` has a held-out variant.
pub fn is_novel(category: Category, tags: &[&str]) -> bool {
    held_out(category).is_some_and(|v| v.matches(tags))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_variant_per_category_in_category_order() {
        assert_eq!(HELD_OUT.len(), Category::ALL.len());
        for (v, &c) in HELD_OUT.iter().zip(Category::ALL) {
            assert_eq!(v.category, c);
            assert!(!v.tags.is_empty());
        }
    }

    #[test]
    fn a_variant_needs_all_its_tags() {
        assert!(is_novel(Category::Chair, &["legs", "arms", "spindle_back"]));
        assert!(!is_novel(Category::Chair, &["arms", "slat_back"]));
        assert!(!is_novel(Category::Table, &["arms", "spindle_back"]));
    }
}
