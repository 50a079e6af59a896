from setuptools import find_packages, setup

package_name = 'fumsnake_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'tests']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='FUM-Snake 5 developers',
    maintainer_email='fumsnake@example.org',
    description='The simulated FUM-Snake 5: a MuJoCo plant behind the mock hardware',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant = fumsnake_sim.plant_node:main',
            'run_plant = fumsnake_sim.run_plant:main',
        ],
    },
)
