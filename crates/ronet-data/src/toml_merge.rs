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

/// The first key path (`a.b.c`, keys in sorted order) where two tables differ, with the value on
/// each side (`-` where the key is absent).
pub fn first_difference(a: &toml::Table, b: &toml::Table) -> Option<(String, String, String)> {
    difference_under("", a, b)
}

fn difference_under(
    path: &str,
    a: &toml::Table,
    b: &toml::Table,
) -> Option<(String, String, String)> {
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    keys.into_iter().find_map(|k| {
        let key = if path.is_empty() {
            k.to_owned()
        } else {
            format!("{path}.{k}")
        };
        match (a.get(k), b.get(k)) {
            (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
                difference_under(&key, x, y)
            }
            (Some(x), Some(y)) if x == y => None,
            (x, y) => {
                let shown = |v: Option<&toml::Value>| v.map_or("-".into(), |v| v.to_string());
                Some((key, shown(x), shown(y)))
            }
        }
    })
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
