use super::*;

/// One revolute joint whose moving link has the given mass and inertia attributes.
fn one_link(mass: &str, inertia: &str) -> String {
    format!(
        r#"<robot name="r"><link name="base"/>
  <link name="arm"><inertial><origin xyz="0.1 0 0"/><mass value="{mass}"/>
<inertia {inertia}/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>
<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#
    )
}

fn diag(ixx: f64, iyy: f64, izz: f64) -> String {
    format!(r#"ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}""#)
}

fn inertial_reason(xml: &str) -> String {
    match Chain::from_urdf_str(xml) {
        Err(UrdfError::InvalidInertial { link, reason, .. }) => {
            assert_eq!(link, "arm");
            reason.to_string()
        }
        other => panic!("expected an inertial error, got {other:?}"),
    }
}

#[test]
fn inertia_must_satisfy_the_triangle_inequality_in_every_axis() {
    // izz > ixx + iyy, then the cyclic cases.
    for (a, b, c) in [(0.01, 0.01, 0.05), (0.05, 0.01, 0.01), (0.01, 0.05, 0.01)] {
        let r = inertial_reason(&one_link("1", &diag(a, b, c)));
        assert!(r.contains("triangle inequality"), "{r}");
    }
    // Equality (a thin disc: izz = ixx + iyy) is a real body.
    Chain::from_urdf_str(&one_link("1", &diag(0.01, 0.01, 0.02))).unwrap();
    // Off-diagonal terms: the principal moments decide. The tensor
    // [[a, d, 0], [d, a, 0], [0, 0, c]] has moments a - d, a + d, c.
    let rotated = r#"ixx="0.02" ixy="0.015" ixz="0" iyy="0.02" iyz="0" izz="0.03""#; // 0.005 0.035 0.03
    Chain::from_urdf_str(&one_link("1", rotated)).unwrap();
    let bad = r#"ixx="0.02" ixy="0.019" ixz="0" iyy="0.02" iyz="0" izz="0.035""#; // 0.001 0.039 0.035
    let r = inertial_reason(&one_link("1", bad));
    assert!(r.contains("triangle inequality"), "{r}");
}

#[test]
fn inertia_must_be_positive_definite_and_need_a_mass() {
    let r = inertial_reason(&one_link("1", &diag(0.01, 0.01, 0.0)));
    assert!(r.contains("not positive definite"), "{r}");
    let r = inertial_reason(&one_link("1", &diag(0.01, -0.01, 0.01)));
    assert!(r.contains("not positive definite"), "{r}");
    let r = inertial_reason(&one_link("0", &diag(0.01, 0.01, 0.01)));
    assert!(r.contains("positive mass"), "{r}");
    // A point mass (zero inertia about its centre) and a massless link stay accepted.
    Chain::from_urdf_str(&one_link("1", &diag(0.0, 0.0, 0.0))).unwrap();
    let e = Chain::from_urdf_str(&one_link("0", &diag(0.0, 0.0, 0.0))).unwrap_err();
    assert!(matches!(e, UrdfError::MasslessSubtree { .. }), "{e}");
    // The message names the link and the file.
    let e = Chain::from_urdf_str(&one_link("1", &diag(0.01, 0.01, 0.05))).unwrap_err();
    let m = e.to_string();
    assert!(m.contains("link `arm`") && m.contains("<string>"), "{m}");
}

fn nested(depth: usize) -> String {
    // `depth` levels in all: the robot element and depth - 1 ignored elements inside it.
    let inner = depth - 1;
    format!(
        "{}<robot name=\"r\"><link name=\"base\"/>{}{}</robot>",
        "<?xml version=\"1.0\"?>",
        "<a>".repeat(inner),
        "</a>".repeat(inner)
    )
}

#[test]
fn xml_nesting_beyond_the_limit_is_refused_before_parsing() {
    // 20 000 levels overflowed the parser's stack; now an error names the file and line.
    let e = Chain::from_urdf_str(&nested(20_000)).unwrap_err();
    assert!(
        matches!(
            e,
            UrdfError::TooDeep {
                line: 1,
                limit: MAX_URDF_DEPTH,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("<string>"), "{e}");
    let e = Chain::from_urdf_str(&nested(MAX_URDF_DEPTH + 1)).unwrap_err();
    assert!(matches!(e, UrdfError::TooDeep { .. }), "{e}");
    // At the limit the parser runs (in a test thread's 2 MiB stack, like a worker
    // thread's) and reports what is really wrong: no joint.
    let e = Chain::from_urdf_str(&nested(MAX_URDF_DEPTH)).unwrap_err();
    assert!(matches!(e, UrdfError::NoMovableJoint { .. }), "{e}");
}

#[test]
fn the_depth_scan_skips_comments_declarations_and_quoted_brackets() {
    // Empty-element tags close themselves: <c> is the second level, <b/> does not count.
    assert_eq!(xml_depth_beyond("<a><b/><c></c></a>", 2), None);
    assert_eq!(xml_depth_beyond("<a><b/><c></c></a>", 1), Some(7));
    assert_eq!(xml_depth_beyond("<a><b><c/></b></a>", 1), Some(3));
    assert_eq!(xml_depth_beyond("<a><b><c/></b></a>", 2), None);
    assert_eq!(xml_depth_beyond("<a><!-- <b><c> --></a>", 1), None);
    assert_eq!(xml_depth_beyond("<a><![CDATA[<b><c>]]></a>", 1), None);
    assert_eq!(xml_depth_beyond("<?xml version=\"1.0\"?><a/>", 0), None);
    assert_eq!(
        xml_depth_beyond("<!DOCTYPE a [<!ELEMENT a ANY>]><a x=\"<b>\" y='/>'></a>", 1),
        None
    );
    // An unterminated tag at the end counts as open, and nothing panics.
    assert_eq!(xml_depth_beyond("<a><b", 1), Some(3));
    assert_eq!(xml_depth_beyond("<", 0), Some(0));
    assert_eq!(xml_depth_beyond("", 0), None);
}
