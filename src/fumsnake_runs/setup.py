from setuptools import find_packages, setup

package_name = 'fumsnake_runs'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='FUM-Snake 5 developers',
    maintainer_email='fumsnake@example.org',
    description='Recorded runs of the FUM-Snake 5: bags written, read, recovered, reindexed '
                'and analysed',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            # also installed under fumsnake_dynamics, their name of the contract (its setup.py)
            'analyze = fumsnake_runs.analyze:main',
            'reindex = fumsnake_runs.reindex:main',
        ],
    },
)
