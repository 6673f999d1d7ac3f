//! Config files that give only the keys they change: the file's TOML table merged over the
//! defaults' table (written once, in the shipped TOML file), then read as the complete config.

/// Recursively merges `over` into `base`: tables merge key by key, anything else replaces.
pub fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (key, value) in over {
        match (base.get_mut(key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn tables_merge_key_by_key_and_values_replace() {
        let mut base: toml::Table = toml::from_str("a = 1\n[t]\nx = 1\ny = 2\n").unwrap();
        let over: toml::Table = toml::from_str("b = 3\n[t]\ny = 5\n").unwrap();
        super::merge(&mut base, &over);
        let want: toml::Table = toml::from_str("a = 1\nb = 3\n[t]\nx = 1\ny = 5\n").unwrap();
        assert_eq!(base, want);
    }
}
