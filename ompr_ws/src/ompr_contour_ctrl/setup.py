from glob import glob

from setuptools import find_packages, setup

package_name = 'ompr_contour_ctrl'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='OMPR contour control developers',
    maintainer_email='ompr-dev@example.org',
    description=(
        'OMPR trajectories (eq. 57, Fig. 4), Frenet frame and contour error models (eqs. 29-39), '
        'cross-coupling + feedforward contour control (eqs. 37-44, Fig. 7), and the planner and '
        'controller nodes.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'trajectory_planner = ompr_contour_ctrl.executables:trajectory_planner',
            'contour_controller = ompr_contour_ctrl.executables:contour_controller',
            'stability_report = ompr_contour_ctrl.nodes.stability_report:main',
        ],
    },
)
