from glob import glob

from setuptools import find_packages, setup

package_name = 'ompr_sim_plant'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/profiles', glob('config/profiles/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='OMPR contour control developers',
    maintainer_email='ompr-dev@example.org',
    description=(
        'OMPR parallel-module servo plant simulator (Fig. 8, eq. 36, dynamics eqs. 25-27) behind '
        'the servo command and joint state topics.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'servo_plant = ompr_sim_plant.executables:servo_plant',
        ],
    },
)
