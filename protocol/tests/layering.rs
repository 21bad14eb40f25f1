//! Architecture invariant: `protocol` knows nothing of Zenoh, tokio or HTTP. Its only
//! dependencies are serde, serde_json and thiserror.

#[test]
fn depends_only_on_serde_and_thiserror() {
    let manifest = include_str!("../Cargo.toml");
    let mut in_deps = false;
    let mut deps = Vec::new();
    for line in manifest.lines().map(str::trim) {
        if line.starts_with('[') {
            in_deps = line == "[dependencies]";
            continue;
        }
        if in_deps && !line.is_empty() && !line.starts_with('#') {
            let name = line.split(['=', '.', ' ']).next().unwrap_or_default();
            deps.push(name.to_owned());
        }
    }
    deps.sort();
    assert_eq!(deps, ["serde", "serde_json", "thiserror"]);
}
