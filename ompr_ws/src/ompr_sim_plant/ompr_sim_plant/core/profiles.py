"""Plant profiles: named ROS 2 parameter files shipped in config/profiles/ of this package
(installed to share/ompr_sim_plant/config/profiles/), chosen with `--profile NAME` by
scripts/run_experiment.sh, scripts/run_paper_experiments.sh and the batch mode.

    ideal       the default: today's plant (the controller's model is the plant, exact
                encoders, no latency in lock-step, rigid transmissions)
    prototype   the imperfections of a real OMPR, each sized in docs/assumptions.md P20

A profile is a parameter layer under the run's own values and the user's --params file.
A name may also be the path of a parameter file of one's own (ending in .yaml).
Pure: no rclpy.
"""

import os
import pathlib

from ompr_kinematics.core.package_files import package_config_file

__all__ = ['DEFAULT_PROFILE', 'ProfileError', 'profile_file', 'available_profiles']

DEFAULT_PROFILE = 'ideal'
_PACKAGE = 'ompr_sim_plant'
_SOURCE = pathlib.Path(__file__).resolve().parents[2]      # the package's source folder


class ProfileError(ValueError):
    """An unknown profile name or a missing profile file."""


def _folder():
    return package_config_file(_PACKAGE, 'profiles', _SOURCE)


def available_profiles():
    """The names of the shipped profiles, sorted."""
    folder = _folder()
    if not folder.is_dir():
        folder = _SOURCE / 'config' / 'profiles'
    return sorted(p.stem for p in folder.glob('*.yaml'))


def profile_file(name) -> pathlib.Path:
    """The parameter file of profile `name` (a shipped profile's name, or a path to a
    .yaml file); ProfileError naming the known profiles otherwise."""
    name = str(name)
    if name.endswith(('.yaml', '.yml')) or os.sep in name:
        path = pathlib.Path(name)
        if not path.is_file():
            raise ProfileError('--profile: profile file %s does not exist' % name)
        return path.resolve()
    path = package_config_file(_PACKAGE, 'profiles/%s.yaml' % name, _SOURCE)
    if not path.is_file():
        raise ProfileError('--profile: unknown profile %r (known: %s; or a .yaml file)'
                           % (name, ', '.join(available_profiles())))
    return path
