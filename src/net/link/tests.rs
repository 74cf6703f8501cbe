use super::*;

/// A `[network]` table as the scenario layer reads it: `model` is the tag.
#[derive(Debug, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case")]
enum NetworkTable {
    Ideal(LinkConfig),
    Delay(LinkConfig),
    Loss(LinkConfig),
}

#[derive(Debug, Deserialize)]
struct Scenario {
    network: NetworkTable,
}

#[test]
fn parses_the_documented_table_under_a_model_tag() {
    let text = r#"
        [network]
        model = "delay"
        delay = { kind = "uniform", min = "0 ms", max = "20 ms" }
        loss = 0.3
        [[network.direction]]
        from = "plant"
        to = "controller"
        loss = 0.1
        delay = { kind = "empirical", table = [["5 ms", 0.25], ["10 ms", 0.75]] }
    "#;
    let s: Scenario = toml::from_str(text).unwrap();
    let NetworkTable::Delay(cfg) = s.network else {
        panic!("wrong model")
    };
    assert_eq!(
        cfg.delay,
        DelaySpec::Uniform {
            min: SimDuration::ZERO,
            max: SimDuration::from_millis(20)
        }
    );
    assert_eq!(cfg.loss, 0.3);
    assert_eq!(cfg.directions.len(), 1);
    assert_eq!(cfg.directions[0].loss, Some(0.1));
    assert_eq!(
        cfg.directions[0].delay,
        Some(DelaySpec::Empirical {
            table: vec![
                (SimDuration::from_millis(5), 0.25),
                (SimDuration::from_millis(10), 0.75)
            ]
        })
    );
    let s: Scenario = toml::from_str("[network]\nmodel = \"ideal\"\n").unwrap();
    assert!(matches!(s.network, NetworkTable::Ideal(c) if c == LinkConfig::default()));
    let s: Scenario = toml::from_str(
        "[network]\nmodel = \"loss\"\nloss = 0.5\ndelay = { kind = \"exponential\", mean = \"2 ms\", offset = \"1 ms\" }\n",
    )
    .unwrap();
    assert!(matches!(s.network, NetworkTable::Loss(c) if c.loss == 0.5));
}

#[test]
fn rejects_unknown_keys_and_bad_values() {
    for bad in [
        "[network]\nmodel = \"delay\"\nlos = 0.3\n",
        "[network]\nmodel = \"delay\"\ndelay = { kind = \"constant\", value = \"5 ms\", x = 1 }\n",
        "[network]\nmodel = \"delay\"\ndelay = { kind = \"gamma\", value = \"5 ms\" }\n",
        "[network]\nmodel = \"delay\"\ndelay = { kind = \"constant\", value = \"5\" }\n",
        "[network]\nmodel = \"delay\"\n[[network.direction]]\nfrom = \"a\"\nto = \"b\"\nlate = 1\n",
    ] {
        assert!(toml::from_str::<Scenario>(bad).is_err(), "accepted: {bad}");
    }
    let names = vec!["a".to_string(), "b".to_string()];
    let f = StreamFactory::new(1, 0);
    let with = |text: &str| {
        let cfg: LinkConfig = toml::from_str(text).unwrap();
        LinkNetwork::new(&cfg, &names, &f).err()
    };
    assert!(matches!(
        with("loss = 1.5"),
        Some(LinkConfigError::LossOutOfRange { .. })
    ));
    assert!(matches!(
        with("loss = -0.1"),
        Some(LinkConfigError::LossOutOfRange { .. })
    ));
    assert!(matches!(
        with("loss = nan"),
        Some(LinkConfigError::LossOutOfRange { .. })
    ));
    assert!(matches!(
        with("delay = { kind = \"uniform\", min = \"2 ms\", max = \"1 ms\" }"),
        Some(LinkConfigError::UniformMinAboveMax { .. })
    ));
    assert!(matches!(
        with("delay = { kind = \"empirical\", table = [[\"1 ms\", 0.5]] }"),
        Some(LinkConfigError::BadEmpiricalTable { .. })
    ));
    assert!(matches!(
        with("delay = { kind = \"empirical\", table = [] }"),
        Some(LinkConfigError::BadEmpiricalTable { .. })
    ));
    assert!(matches!(
        with("delay = { kind = \"empirical\", table = [[\"1 ms\", 1.5], [\"2 ms\", -0.5]] }"),
        Some(LinkConfigError::BadEmpiricalTable { .. })
    ));
    assert!(matches!(
        with("[[direction]]\nfrom = \"a\"\nto = \"c\"\n"),
        Some(LinkConfigError::UnknownNode(_))
    ));
    assert!(matches!(
        with("[[direction]]\nfrom = \"a\"\nto = \"a\"\n"),
        Some(LinkConfigError::SelfDirection(_))
    ));
    assert!(matches!(
        with("[[direction]]\nfrom = \"a\"\nto = \"b\"\n[[direction]]\nfrom = \"a\"\nto = \"b\"\n"),
        Some(LinkConfigError::DuplicateDirection { .. })
    ));
    assert!(matches!(
        with("[[direction]]\nfrom = \"a\"\nto = \"b\"\nloss = 2.0\n"),
        Some(LinkConfigError::LossOutOfRange { .. })
    ));
    let dup = vec!["a".to_string(), "a".to_string()];
    assert!(matches!(
        LinkNetwork::new(&LinkConfig::default(), &dup, &f).err(),
        Some(LinkConfigError::DuplicateNode(_))
    ));
}
