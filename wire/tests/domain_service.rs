//! A gripper domain's iceoryx2 resources are files under the domain directory, none in
//! /dev/shm (`DomainService`): publish, subscribe, request and notify between two nodes in
//! one domain, then look where every resource is.

use iceoryx2::prelude::*;
use microgrip_wire::domain_service::DomainService;
use std::os::unix::fs::PermissionsExt;

fn config(root: &std::path::Path, prefix: &str) -> iceoryx2::config::Config {
    let mut c = iceoryx2::config::Config::default();
    let mut r = root.display().to_string();
    r.push('/');
    c.global
        .set_root_path(&iceoryx2_bb_system_types::path::Path::new(r.as_bytes()).unwrap());
    c.global.prefix =
        iceoryx2_bb_system_types::file_name::FileName::new(prefix.as_bytes()).unwrap();
    c
}

#[test]
fn every_resource_is_a_file_under_the_domain_root_none_in_dev_shm() {
    set_log_level(LogLevel::Error);
    let dir =
        std::path::PathBuf::from(format!("/dev/shm/mg-domain-service-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o2770)).unwrap();
    let prefix = format!("mgt{}_", std::process::id());
    let cfg = config(&dir.join("iox2"), &prefix);
    let node = |n: &str| {
        NodeBuilder::new()
            .name(&n.try_into().unwrap())
            .config(&cfg)
            .create::<DomainService>()
            .unwrap()
    };
    let (a, b) = (node("a"), node("b"));
    let name: ServiceName = "microgrip/test/state".try_into().unwrap();
    let svc_a = a
        .service_builder(&name)
        .publish_subscribe::<u64>()
        .open_or_create()
        .unwrap();
    let svc_b = b
        .service_builder(&name)
        .publish_subscribe::<u64>()
        .open()
        .unwrap();
    let publisher = svc_a.publisher_builder().create().unwrap();
    let subscriber = svc_b.subscriber_builder().create().unwrap();
    let ev_a = a.service_builder(&name).event().open_or_create().unwrap();
    let ev_b = b.service_builder(&name).event().open().unwrap();
    let listener = ev_b.listener_builder().create().unwrap();
    let notifier = ev_a.notifier_builder().create().unwrap();
    publisher.send_copy(42).unwrap();
    notifier.notify().unwrap();
    let mut woke = false;
    listener
        .timed_wait(|_| woke = true, std::time::Duration::from_secs(1))
        .unwrap();
    assert!(woke);
    assert_eq!(*subscriber.receive().unwrap().expect("a sample"), 42);
    // Where they are: files under the domain directory, nothing of the prefix in /dev/shm.
    let in_shm: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path())
        .collect();
    assert!(in_shm.is_empty(), "in /dev/shm: {in_shm:?}");
    let mut files = Vec::new();
    let mut stack = vec![dir.clone()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            if e.file_type().unwrap().is_dir() {
                stack.push(e.path());
            } else {
                files.push(e.file_name().to_string_lossy().into_owned());
            }
        }
    }
    for kind in [".data", ".dynamic", ".connection", ".global_mgmt"] {
        assert!(
            files.iter().any(|f| f.ends_with(kind)),
            "no {kind} file in {files:?}"
        );
    }
    drop((
        publisher, subscriber, listener, notifier, svc_a, svc_b, ev_a, ev_b, a, b,
    ));
    let _ = std::fs::remove_dir_all(&dir);
}
