"""
The in-process system built from what each node would read: files, then ``--set``.

Each object must get its own node's parameters (a value set for one node only reaches that
node's object), so that ``p3at sim`` runs the system ``p3at launch`` starts.
"""

import numpy as np
from p3at_nmpc.app.params import default_params_file
from p3at_nmpc.app.system import node_values, PLANT, simulation, system_nodes
from p3at_nmpc.config import ConfigError
from p3at_nmpc.control.dfl import DflController
from p3at_nmpc.estimation.ekf import Ekf
from p3at_nmpc.loop.simulation import Simulation
import pytest

FILES = [default_params_file()]


def test_the_system_is_plant_estimator_controller_and_the_simulation_section():
    assert system_nodes('mhe', 'nmpc') == ['p3at_plant', 'mhe_estimator', 'nmpc_controller',
                                           'p3at_sim']
    assert system_nodes('ekf', 'dfl')[1:3] == ['ekf_estimator', 'dfl_controller']
    assert PLANT == 'p3at_plant'
    with pytest.raises(KeyError, match="unknown estimator 'ukf'"):
        system_nodes('ukf', 'dfl')


def test_overrides_reach_exactly_the_nodes_that_declare_them():
    values = node_values(FILES, 'ekf', 'dfl', ['dt=0.2', 'innovation_gate=3',
                                               'transport.drop=0.1', 'p3at_plant:seed=9'])
    assert all(values[n]['dt'] == 0.2 for n in values)  # shared: every node and p3at_sim
    assert values['ekf_estimator']['innovation_gate'] == 3.0
    assert 'innovation_gate' not in values['dfl_controller']
    assert values['p3at_sim']['transport.drop'] == 0.1
    assert 'transport.drop' not in values['p3at_plant']
    assert values['p3at_plant']['seed'] == 9
    assert values['ekf_estimator']['seed'] == node_values(FILES, 'ekf', 'dfl')[
        'ekf_estimator']['seed']  # the file's, untouched


@pytest.mark.parametrize('overrides, words', [
    (['window=2.0'], "no launched node has a parameter 'window'"),  # an MHE parameter
    (['mhe_estimator:dt=0.2'], "no node 'mhe_estimator' is launched"),
])
def test_an_override_no_node_of_the_system_takes_is_refused(overrides, words):
    with pytest.raises(ConfigError, match=words):
        node_values(FILES, 'ekf', 'dfl', overrides)


def test_each_object_is_built_from_its_own_node_s_values():
    values = node_values(FILES, 'ekf', 'dfl', [
        'kp=2.5', 'innovation_gate=4', 'rate=50', 'transport.drop=0.2',
        'ekf_estimator:initial_estimate=[1.0, -1.0, 0.5]', 'cmd_vel_timeout=0.7'])
    sim = simulation('ekf', 'dfl', values, duration=3.0)
    assert isinstance(sim, Simulation) and sim.duration == 3.0
    assert isinstance(sim.controller, DflController) and sim.controller.config.kp == 2.5
    assert isinstance(sim.estimator, Ekf) and sim.estimator.config.innovation_gate == 4.0
    assert sim.plant.config.rate == 50.0 and sim.plant.config.cmd_vel_timeout == 0.7
    assert sim.estimator_loop.config.cmd_vel_timeout == 0.7
    assert sim.transport.drop == 0.2
    # the estimator's prior is its own node's; the plant's world keeps the file's
    np.testing.assert_array_equal(sim.estimator.estimate()[0], [1.0, -1.0, 0.5])
    assert sim.shared.initial_estimate != (1.0, -1.0, 0.5)


def test_a_bad_value_of_any_node_is_a_config_error_before_anything_runs():
    values = node_values(FILES, 'ekf', 'dfl')
    values['dfl_controller'] = dict(values['dfl_controller'], kp=-1.0)
    with pytest.raises(ConfigError, match="'kp' = -1.0"):
        simulation('ekf', 'dfl', values, duration=1.0)
    values = node_values(FILES, 'ekf', 'dfl')
    values['p3at_sim'] = {'transport.controller_phase': 2.0}
    with pytest.raises(ConfigError, match='transport.controller_phase'):
        simulation('ekf', 'dfl', values, duration=1.0)
