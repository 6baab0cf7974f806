//! The DDN demand bank: needs phrased the way people say them, most of them indirect, each with the
//! categories that satisfy it, split into train and val families. [`TEMPLATE`] is the first
//! suites' twelve direct demands (`ddn-template`).
//!
//! Planner code never reads this table; the agent's own knowledge of what objects are for is
//! written for homes in general (`dcon::affordances` in the agent crate).

use crate::phrasing::Split;

/// One demand: what a person says and the categories that satisfy it.
#[derive(Debug, Clone, Copy)]
pub struct Demand {
    pub text: &'static str,
    pub satisfied_by: &'static [&'static str],
}

const fn d(text: &'static str, satisfied_by: &'static [&'static str]) -> Demand {
    Demand { text, satisfied_by }
}

const DRINK: &[&str] = &["bottle", "cup", "fridge", "sink", "kettle"];
const FOOD: &[&str] = &["fridge", "fruit_bowl", "oven", "microwave"];
const SCREEN: &[&str] = &["tv_monitor", "laptop"];
const READ: &[&str] = &["book", "bookshelf"];
const LIE: &[&str] = &["bed", "sofa"];
const SEAT: &[&str] = &["chair", "sofa", "stool", "armchair"];
const COMPUTER: &[&str] = &["laptop", "desk"];

/// The first suites' demands (`*-template`).
pub const TEMPLATE: &[Demand] = &[
    d("I am thirsty.", DRINK),
    d("I am hungry.", FOOD),
    d("I want to watch a movie.", SCREEN),
    d("I need to wash my hands.", &["sink"]),
    d("I want to read something.", READ),
    d("I am tired and want to lie down.", LIE),
    d("I need to use the toilet.", &["toilet"]),
    d("I have some work to do on a computer.", COMPUTER),
    d("I want to take a bath.", &["bathtub"]),
    d("I would like to sit down.", SEAT),
    d("I need to dry my hands.", &["towel"]),
    d("I want to do the laundry.", &["washing_machine"]),
];

/// Train family: tune on these.
pub const TRAIN: &[Demand] = &[
    d("I could use a drink.", DRINK),
    d("I need some water.", DRINK),
    d("I'm really thirsty after that run.", DRINK),
    d("I'm starving.", FOOD),
    d("I want a snack.", FOOD),
    d("I'd love a cup of tea.", &["kettle", "cup"]),
    d("I want to warm up my leftovers.", &["microwave", "oven"]),
    d("I want to bake a cake.", &["oven"]),
    d("I need to keep this milk cold.", &["fridge"]),
    d("I want to watch a film.", SCREEN),
    d("I'd like to catch the football match.", &["tv_monitor"]),
    d("My hands are sticky.", &["sink"]),
    d("I need to rinse this plate.", &["sink"]),
    d("I'm in the mood for a good novel.", READ),
    d("I need to look something up in a dictionary.", READ),
    d("I am exhausted.", LIE),
    d("I want to take a nap.", LIE),
    d("I need to pee.", &["toilet"]),
    d("Where can I relieve myself?", &["toilet"]),
    d("I have a report to write.", COMPUTER),
    d("I need to check my email.", COMPUTER),
    d("I want a long soak.", &["bathtub"]),
    d("My feet hurt.", SEAT),
    d("I'd like to sit down for a moment.", SEAT),
    d("My hands are wet.", &["towel"]),
    d("My clothes are dirty.", &["washing_machine"]),
    d("I need to throw this wrapper away.", &["trash_can"]),
    d("It's too dark in here.", &["lamp"]),
    d("I want to water the flowers.", &["plant"]),
    d("I need to hang up my coat.", &["wardrobe"]),
    d("I want to eat dinner at a table.", &["dining_table"]),
    d(
        "I need to chop some vegetables.",
        &["counter", "dining_table"],
    ),
    d("I need to write a letter by hand.", &["desk"]),
    d(
        "I want to put my glasses down next to my bed.",
        &["nightstand"],
    ),
    d("I need something soft for my head.", &["pillow", "bed"]),
    d(
        "I want something healthy to eat.",
        &["fruit_bowl", "fridge"],
    ),
    d("I need to put away these dishes.", &["cabinet"]),
];

/// Val family: report these; never tuned on.
pub const VAL: &[Demand] = &[
    d("My throat is parched.", DRINK),
    d("I'm dying for something to drink.", DRINK),
    d("Get me something to quench my thirst.", DRINK),
    d("My stomach is growling.", FOOD),
    d("I skipped lunch and need a bite.", FOOD),
    d("I want to make some coffee.", &["kettle", "cup"]),
    d("My soup has gone cold.", &["microwave", "oven"]),
    d("Where can I chill these drinks?", &["fridge"]),
    d("My favourite series starts in five minutes.", SCREEN),
    d("Let's binge a show tonight.", SCREEN),
    d("I got paint all over my fingers.", &["sink"]),
    d("I want to brush my teeth.", &["sink"]),
    d("I'd like to get lost in a story.", READ),
    d("I can barely keep my eyes open.", LIE),
    d("My back hurts and I need to lie flat.", LIE),
    d("Nature is calling.", &["toilet"]),
    d("I have a spreadsheet to finish.", COMPUTER),
    d("I have a video call in a minute.", COMPUTER),
    d(
        "I'd like to relax in hot water with some bubbles.",
        &["bathtub"],
    ),
    d("My legs are tired from standing all day.", SEAT),
    d("I need to take a seat.", SEAT),
    d("I just washed my face and it's dripping.", &["towel"]),
    d("These shirts need washing.", &["washing_machine"]),
    d("Where does this rubbish go?", &["trash_can"]),
    d("I can't see a thing, I need more light.", &["lamp"]),
    d("I'd like something green to look at.", &["plant"]),
    d("Where can I find a clean shirt?", &["wardrobe"]),
    d("Where should we serve the meal?", &["dining_table"]),
    d(
        "I need a surface to roll out some dough.",
        &["counter", "dining_table"],
    ),
    d("I have homework to do.", &["desk", "laptop"]),
    d(
        "Where can I leave my alarm clock by the bed?",
        &["nightstand"],
    ),
    d(
        "My neck needs support while I rest.",
        &["pillow", "bed", "sofa"],
    ),
    d("I could go for an apple.", &["fruit_bowl", "fridge"]),
    d("Where do we keep the spare batteries?", &["cabinet"]),
    d("I need to boil some water for pasta.", &["kettle", "oven"]),
];

/// The demands of `split`.
pub fn bank(split: Split) -> &'static [Demand] {
    match split {
        Split::Train => TRAIN,
        Split::Val => VAL,
        Split::Template => TEMPLATE,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sixty_demands_with_known_categories_and_disjoint_splits() {
        assert!(TRAIN.len() + VAL.len() >= 60, "{}", TRAIN.len() + VAL.len());
        for dm in TEMPLATE.iter().chain(TRAIN).chain(VAL) {
            assert!(!dm.satisfied_by.is_empty(), "{}", dm.text);
            for c in dm.satisfied_by {
                assert!(crate::categories::index_of(c).is_some(), "{}: {c}", dm.text);
            }
        }
        for v in VAL {
            assert!(
                !TRAIN.iter().chain(TEMPLATE).any(|t| t.text == v.text),
                "{}",
                v.text
            );
        }
    }
}
