from glob import glob

from setuptools import find_packages, setup

package_name = 'fumsnake_description'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # config/ is a link to the repository's top-level config/: one copy of every robot file.
        ('share/' + package_name + '/config',
         sorted(glob('config/*.yaml')) + sorted(glob('config/*.xml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='FUM-Snake 5 developers',
    maintainer_email='fumsnake@example.org',
    description='FUM-Snake 5 robot configuration, schema and loader',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'check_config = fumsnake_description.check_config:main',
        ],
    },
)
