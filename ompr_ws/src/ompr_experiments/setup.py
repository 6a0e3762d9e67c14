from glob import glob

from setuptools import find_packages, setup

package_name = 'ompr_experiments'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/studies', glob('config/studies/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='OMPR contour control developers',
    maintainer_email='ompr-dev@example.org',
    description=(
        "OMPR experiments: rosbag2 MCAP recorder node, bag inspection tool, experiment configs and"
        " the paper's experiment matrix."
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'doctor = ompr_experiments.nodes.doctor:main',
            'recorder = ompr_experiments.executables:recorder',
            'bag_tool = ompr_experiments.cli.bag_tool:main',
            'catalog = ompr_experiments.cli.catalog:main',
            'batch = ompr_experiments.cli.batch:main',
            'plant_and_controller = ompr_experiments.executables:plant_and_controller',
            'marker_publisher = ompr_experiments.executables:marker_publisher',
            'study = ompr_experiments.cli.study:main',
        ],
    },
)
