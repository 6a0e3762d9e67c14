from glob import glob

from setuptools import find_packages, setup

package_name = 'ompr_kinematics'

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
        'OMPR robot model: frames (eq. 1), serial wrist inverse solution (eqs. 2-10), 3UPS+UP '
        'parallel kinematics (eqs. 11-24) and dynamics (eqs. 25-27), and the offline serial '
        'inverse solution node.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'serial_inverse_solver = ompr_kinematics.executables:serial_inverse_solver',
        ],
    },
)
