from glob import glob

from setuptools import find_packages, setup

package_name = 'fumsnake_dynamics'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='FUM-Snake 5 developers',
    maintainer_email='fumsnake@example.org',
    description='Gibbs-Appell dynamics and torque prediction for the FUM-Snake 5',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'simulate = fumsnake_dynamics.simulate:main',
            'dynamics_node = fumsnake_dynamics.dynamics_node:main',
            # analyze and reindex are fumsnake_runs' (ros2 run fumsnake_runs analyze); installed
            # here too, because `ros2 run fumsnake_dynamics analyze` and `reindex` are contract
            'analyze = fumsnake_runs.analyze:main',
            'reindex = fumsnake_runs.reindex:main',
            'identify = fumsnake_dynamics.identify:main',
        ],
    },
)
