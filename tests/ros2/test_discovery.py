"""The ROS discovery variables as rmw_cyclonedds_cpp maps them, and Cyclone taking every result."""

from __future__ import annotations

import pytest

from service.ros2.discovery import Discovery, DiscoveryRange, ros_domain_id

LOCALHOST_XML = (
    "<CycloneDDS><Domain><General><AllowMulticast>false</AllowMulticast></General>"
    "<Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>"
    '<Peers><Peer address="localhost"/>{peers}</Peers></Discovery></Domain></CycloneDDS>'
)


@pytest.mark.parametrize(("value", "domain"), [(None, 0), ("", 0), ("  ", 0), ("7", 7), (" 42 ", 42), ("232", 232)])
def test_ros_domain_id_as_rcl_reads_it(value, domain):
    assert ros_domain_id(value) == domain


@pytest.mark.parametrize("value", ["robot7", "-1", "233", "1.5"])
def test_a_bad_ros_domain_id_is_refused_naming_it(value):
    with pytest.raises(ValueError, match=f"ROS_DOMAIN_ID={value!r}"):
        ros_domain_id(value)


def test_subnet_the_default_changes_nothing_and_the_uri_passes_through():
    assert Discovery.from_env({}).range is DiscoveryRange.SUBNET
    assert Discovery.from_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": ""}).cyclone_config() == ""
    uri = "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name='eth0'/></Interfaces></General></Domain>"
    assert Discovery.from_env({"CYCLONEDDS_URI": uri}).cyclone_config() == uri


def test_localhost_is_unicast_to_localhost_and_the_static_peers_and_the_uri_comes_last():
    env = {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_STATIC_PEERS": "10.0.0.5; robot.local;",
        "CYCLONEDDS_URI": "file:///c.xml",
    }
    d = Discovery.from_env(env)
    peers = '<Peer address="10.0.0.5"/><Peer address="robot.local"/>'
    assert d.cyclone_config() == LOCALHOST_XML.format(peers=peers) + ",file:///c.xml"


def test_subnet_with_static_peers_keeps_multicast_and_adds_them():
    config = Discovery.from_env({"ROS_STATIC_PEERS": "192.168.1.20"}).cyclone_config()
    assert "AllowMulticast" not in config and '<Peers><Peer address="192.168.1.20"/></Peers>' in config
    assert "<ParticipantIndex>auto</ParticipantIndex>" in config


def test_off_turns_multicast_off_and_tags_the_domain_with_the_pid_so_nothing_matches():
    d = Discovery.from_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF", "ROS_STATIC_PEERS": "10.0.0.5"})
    assert d.static_peers == ()  # rcl reads no peers when discovery is off
    assert d.cyclone_config(pid=4321) == (
        "<CycloneDDS><Domain><General><AllowMulticast>false</AllowMulticast></General>"
        "<Discovery><ParticipantIndex>none</ParticipantIndex><Tag>ros_discovery_off_4321</Tag>"
        "</Discovery></Domain></CycloneDDS>"
    )


def test_system_default_leaves_cyclone_alone_even_with_peers():
    d = Discovery.from_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT", "ROS_STATIC_PEERS": "10.0.0.5"})
    assert d.cyclone_config() == ""


def test_localhost_only_1_wins_over_the_range_and_drops_the_peers():
    env = {"ROS_LOCALHOST_ONLY": "1", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_STATIC_PEERS": "10.0.0.5"}
    d = Discovery.from_env(env)
    assert (d.range, d.static_peers) == (DiscoveryRange.LOCALHOST, ())
    assert Discovery.from_env({"ROS_LOCALHOST_ONLY": "0"}).range is DiscoveryRange.SUBNET


def test_an_unknown_range_means_localhost_as_in_rcl():
    assert Discovery.from_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "everywhere"}).range is DiscoveryRange.LOCALHOST


def test_a_peer_that_would_break_the_xml_is_refused():
    with pytest.raises(ValueError, match="ROS_STATIC_PEERS"):
        Discovery.from_env({"ROS_STATIC_PEERS": 'a"/><Peer address="b'})


@pytest.mark.parametrize("scope", ["OFF", "LOCALHOST", "SUBNET", "SYSTEM_DEFAULT"])
def test_cyclone_takes_every_mapped_configuration(scope):
    pytest.importorskip("cyclonedds", reason="the ros2 extra (cyclonedds) is not installed")
    from cyclonedds.domain import Domain, DomainParticipant

    from service.ros2.bridge import DOMAIN_CONFIG

    d = Discovery.from_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": scope, "ROS_STATIC_PEERS": "127.0.0.1"}, domain_id=220)
    domain_id = 220 + list(DiscoveryRange).index(d.range)
    config = ",".join(c for c in (DOMAIN_CONFIG, d.cyclone_config()) if c)
    domain = Domain(domain_id, config)
    assert DomainParticipant(domain_id).guid is not None
    del domain
