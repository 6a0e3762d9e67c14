from setuptools import find_packages, setup

package_name = 'ompr_strategy_example'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'README.md']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='OMPR contour control developers',
    maintainer_email='ompr-dev@example.org',
    description='An example contour control strategy for the OMPR contour controller.',
    license='Apache-2.0',
    entry_points={
        # the group the controller looks strategies up in: NAME = module:Class
        'ompr_contour_ctrl.strategies': [
            'example_pd = ompr_strategy_example.strategy:NormalPd',
        ],
    },
)
