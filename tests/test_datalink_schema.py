"""The scenario's ``datalink`` section: presets and overrides, the worked example of
docs/scenarios.md, and bad values refused at their field path with nothing built."""

from __future__ import annotations

import copy
import pickle
from pathlib import Path

import pytest
import yaml

from imflysim.datalink.ground import GroundLink
from imflysim.datalink.network import DataLink
from imflysim.errors import ScenarioError
from imflysim.schema.datalink import (
    RADIO_PRESETS,
    AntennaPattern,
    DatalinkSpec,
    ModulationKind,
    RadioPreset,
    RadioSpec,
    radio,
)
from imflysim.sim.scenarios import validate_scenario
from scenario_factory import scenario_dict

DOCS = Path(__file__).parents[1] / "docs"


def _example() -> dict:
    text = (DOCS / "scenarios.md").read_text()
    block = text.split("<!-- datalink example -->", 1)[1].split("```yaml", 1)[1].split("```", 1)[0]
    return yaml.safe_load(block)


def _problems(data: dict) -> dict[str, str]:
    with pytest.raises(ScenarioError) as err:
        validate_scenario(data, "s.yaml")
    return dict(err.value.problems)


def test_no_datalink_block_means_ideal_links():
    s = validate_scenario(scenario_dict(), "s.yaml")
    assert s.datalink is None
    link = DataLink.from_scenario(s)
    assert link.ideal
    assert GroundLink.from_scenario(s).ideal


def test_every_preset_builds_and_overrides_merge_field_by_field():
    for preset in RadioPreset:
        spec = radio(preset)
        assert spec.preset == preset
        assert spec.model_dump(exclude={"preset"}, mode="json")["tx_power_dbm"] == RADIO_PRESETS[preset]["tx_power_dbm"]
    tuned = radio(RadioPreset.SIK_915, antenna={"gain_dbi": 5.0}, modulation={"data_rate_bps": 128_000.0})
    assert tuned.antenna.gain_dbi == 5.0 and tuned.antenna.pattern == AntennaPattern.DIPOLE  # the rest stays
    assert tuned.modulation.data_rate_bps == 128_000.0 and tuned.modulation.bandwidth_hz == 64_000.0
    other = radio(RadioPreset.WIFI_MESH_2G4, modulation={"kind": "lora", "spreading_factor": 7})
    assert other.modulation.kind == ModulationKind.LORA and other.modulation.spreading_factor == 7
    # a dumped radio validates back to itself (the API and pickles carry them)
    assert RadioSpec.model_validate(tuned.model_dump(mode="json")) == tuned
    assert pickle.loads(pickle.dumps(tuned)) == tuned


def test_the_worked_example_validates_and_builds():
    s = validate_scenario(_example(), "example.yaml")
    d = s.datalink
    assert d.inter_uav.radio.tx_power_dbm == 23 and d.inter_uav.group_radios["relay"].antenna.gain_dbi == 5.0
    assert [st.name for st in d.ground_stations] == ["red-gcs", "blue-gcs"]
    assert d.ground_stations[0].radio.antenna.pattern == AntennaPattern.SECTOR
    assert d.models_ground_link
    link = DataLink.from_scenario(s)
    assert not link.ideal and link.count == 8
    assert sorted(set(link.channel_of.tolist())) == [0, 1]  # per-camp channels
    assert link.jamming.names == ["valley-jammer", "town-noise"]
    ground = GroundLink.from_scenario(s)
    assert not ground.ideal and len(ground.stations) == 2


@pytest.mark.parametrize(
    "mutate, path, words",
    [
        (
            lambda d: d["datalink"]["inter_uav"]["radio"].update(tx_power_dbm=99),
            "datalink.inter_uav.radio.tx_power_dbm",
            "less than or equal to 40",
        ),
        (
            lambda d: d["datalink"]["inter_uav"]["radio"].update(preset="nope"),
            "datalink.inter_uav.radio",
            "unknown radio preset 'nope'",
        ),
        (
            lambda d: d["datalink"]["inter_uav"]["radio"].update(modulation={"data_rate_bps": 11e6}),
            "datalink.inter_uav.radio.modulation.ofdm.data_rate_bps",
            "not an 802.11a/g rate",
        ),
        (
            lambda d: d["datalink"]["ground_link"]["radio"].update(modulation={"kind": "lora", "bandwidth_hz": 100e3}),
            "datalink.ground_link.radio.modulation.lora.bandwidth_hz",
            "not a LoRa bandwidth",
        ),
        (lambda d: d["datalink"]["jammers"][0].update(radius_m=100), "datalink.jammers[0]", "either eirp_dbm"),
        (lambda d: d["datalink"]["jammers"][0].update(end_s=10), "datalink.jammers[0]", "must be after start_s"),
        (
            lambda d: d["datalink"]["jammers"][1].update(frequency_hz=2.4e9),
            "datalink.jammers[1]",
            "frequency_hz and bandwidth_hz go together",
        ),
        (
            lambda d: d["datalink"]["ground_stations"].append(copy.deepcopy(d["datalink"]["ground_stations"][0])),
            "datalink",
            "names must be unique",
        ),
        (
            lambda d: d["datalink"]["inter_uav"].update(radio={"preset": "sik_915"}),
            "datalink.inter_uav",
            "tdm is the duplex of a radio pair",
        ),
        (
            lambda d: d["datalink"]["inter_uav"]["propagation"].update(model="okumura"),
            "datalink.inter_uav.propagation.model",
            "free_space",
        ),
        (
            lambda d: d["datalink"]["line_of_sight"].update(k_factor=0),
            "datalink.line_of_sight.k_factor",
            "greater than or equal to 0.5",
        ),
        (lambda d: d["datalink"].update(jamers=[]), "datalink.jamers", "unknown field"),
    ],
)
def test_bad_values_are_refused_at_their_path(mutate, path, words):
    data = _example()
    mutate(data)
    problems = _problems(data)
    assert path in problems, problems
    assert words in problems[path]


@pytest.mark.parametrize(
    "mutate, words",
    [
        (
            lambda d: d["datalink"]["inter_uav"]["group_radios"].update(ghost={"preset": "wifi_mesh_2g4"}),
            "datalink.inter_uav.group_radios: 'ghost' is not a group (scouts, relay, raiders)",
        ),
        (
            lambda d: d["datalink"]["ground_stations"][0].update(camps=["green"]),
            "datalink.ground_stations[0].camps: 'green' is not a camp (red, blue)",
        ),
        (lambda d: d["datalink"]["ground_stations"].pop(1), "datalink.ground_stations: no station serves camp 'blue'"),
        (
            lambda d: d["datalink"]["inter_uav"].update(camp_channels={"green": 2}),
            "datalink.inter_uav.camp_channels: 'green' is not a camp",
        ),
        (
            lambda d: d["datalink"]["inter_uav"].update(
                camp_channels={"red": 0, "blue": 0},
                group_radios={"relay": {"preset": "wifi_mesh_2g4", "modulation": {"kind": "gfsk"}}},
            ),
            "share the channel at 2437 MHz but not a modulation their radios both decode",
        ),
    ],
)
def test_references_are_checked_and_named(mutate, words):
    data = _example()
    mutate(data)
    problems = _problems(data)
    assert any(words in message for message in problems.values()), problems


def test_ofdm_rates_may_share_a_channel():
    data = _example()
    data["datalink"]["inter_uav"]["camp_channels"] = {"red": 0, "blue": 0}
    data["datalink"]["inter_uav"]["group_radios"]["relay"] = {
        "preset": "wifi_mesh_2g4",
        "modulation": {"data_rate_bps": 24e6},
    }
    assert validate_scenario(data, "s.yaml").datalink.channel_of_camp(["red", "blue"]) == {"red": 0, "blue": 0}


def test_a_datalink_can_be_switched_off():
    data = _example()
    data["datalink"]["enabled"] = False
    s = validate_scenario(data, "s.yaml")
    assert DataLink.from_scenario(s).ideal and GroundLink.from_scenario(s).ideal
    assert DatalinkSpec(enabled=False).models_ground_link is False
