//! The pair-config parser on arbitrary text: the controller's `parse_pair` (TOML, unknown
//! fields, types, validation of `[plant]`, `[controller]` and `[design]`) and the plant
//! process's `parse_plant` refuse with an error naming the file, or return a config.

#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz/pair.toml");
    let pair = controller::config::parse_pair(path, text);
    let plant = plant_model::config::parse_plant(path, text);
    match (&pair, &plant) {
        (Ok(pair), Ok(plant)) => assert_eq!(&pair.plant, plant, "two readings of [plant]"),
        // A pair config the controller accepts has a [plant] the plant accepts.
        (Ok(_), Err(e)) => panic!("the controller accepts what the plant refuses: {e}"),
        _ => {}
    }
    for e in [
        pair.err().map(|e| e.to_string()),
        plant.err().map(|e| e.to_string()),
    ]
    .into_iter()
    .flatten()
    {
        assert!(e.starts_with("fuzz/pair.toml: "), "no file in {e:?}");
    }
});
